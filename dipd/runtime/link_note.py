"""The daemon's runtime note: the link it opened, whether it had control, who armed and disarmed.

``dipd safe-stop`` runs after the daemon ends (``ExecStopPost=``), a kill included, and must
act on what *ran*, not on a configuration file that may have been edited since (or broken, or
pointing at another device).  The daemon therefore notes, in one small JSON file of its runtime
directory, the link it opened (its whole ``link`` section), whether dipd holds control of the
thrusters now, whether dipd armed the vehicle, and whether the pilot disarmed it (a word that
outlasts a restart, :class:`~dipd.runtime.arming.Arming`).

Written atomically (a temporary file, then rename) on every change; a failure is logged once and
never raised: the daemon's own stop does not depend on it.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
import typing
from pathlib import Path
from typing import Any

from dipd.config import LinkConfig

log = logging.getLogger(__name__)

NOTE_NAME = "link-state.json"


def note_path(state_file: str) -> Path | None:
    """``link.state_file``, else ``$RUNTIME_DIRECTORY/link-state.json`` (systemd), else None."""
    if state_file:
        return Path(state_file)
    runtime = os.environ.get("RUNTIME_DIRECTORY", "").split(":")[0]
    return Path(runtime) / NOTE_NAME if runtime else None


class StateFile:
    """The note of one daemon run; :meth:`write` merges fields into what the file holds."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._warned = False
        self.data: dict[str, Any] = self.read()

    @classmethod
    def from_config(cls, cfg: LinkConfig) -> StateFile | None:
        path = note_path(cfg.state_file)
        return cls(path) if path is not None else None

    def read(self) -> dict[str, Any]:
        """What the file holds now; {} when there is no readable note."""
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return {}
        return data if isinstance(data, dict) else {}

    def write(self, **fields: Any) -> None:
        self.data.update(fields, pid=os.getpid(), wall_time=time.time())
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(self.data) + "\n")
            os.replace(tmp, self.path)
        except OSError as exc:
            if not self._warned:
                self._warned = True
                log.warning("cannot write the link state file %s: %s (dipd safe-stop will not "
                            "know what ran or whether dipd armed the vehicle)", self.path, exc)

    def read_armed_by_dipd(self) -> bool:
        """What the last daemon noted; False when there is no readable note."""
        return self.read().get("armed_by_dipd") is True

    def opened(self, link: LinkConfig) -> None:
        """The daemon opened ``link``: what ``safe-stop`` reopens after it, whatever the config."""
        self.write(link=link.type, link_config=dataclasses.asdict(link), in_control=False,
                   armed_by_dipd=False)  # an earlier run's note: the pilot's vehicle since


def link_config_of(note: dict[str, Any]) -> LinkConfig | None:
    """The link section a daemon noted (None: no note, or one this dipd cannot read)."""
    data = note.get("link_config")
    if not isinstance(data, dict):
        return None
    try:
        return _rebuild(LinkConfig, data)
    except (TypeError, ValueError) as exc:
        log.warning("the runtime note's link section is unreadable (%s)", exc)
        return None


def _rebuild(cls: type, data: dict[str, Any]) -> Any:
    """A frozen config dataclass from its ``asdict`` (JSON turned its tuples into lists)."""
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue  # written by another version: the default
        value, tp = data[f.name], hints[f.name]
        if dataclasses.is_dataclass(tp):
            if not isinstance(value, dict):
                raise ValueError(f"{f.name} is not a section")
            value = _rebuild(typing.cast(type, tp), value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[f.name] = value
    return cls(**kwargs)
