# config/sim.yaml's simulated vehicle and scene, and a second diver who swims into the path once
# the approach has begun: dipd never closes on a person, so the approach ends (outcome person,
# neutral) instead of arriving. `dipd run --config config/sim_intruder.yaml --once`.
camera:
  source: sim
  sim_scene: intruder
  width: 640
  height: 480
  fps: 30.0
link:
  type: fake
  rate_hz: 20.0
telemetry:
  path: out/run/
