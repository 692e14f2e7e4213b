# dipd configuration: the documented defaults.
#
# Installed as /etc/dipd/dipd.yaml; `dipd --config PATH` or $DIPD_CONFIG pick another file.
# Every key is optional: a missing key takes the default shown here. Unknown keys, wrong types
# and out-of-range values are errors (file:line: key: problem), all reported at once, and dipd
# starts nothing. Check a file with:   dipd check-config FILE
# List every key with its meaning:     dipd check-config --list

pose:                         # BlazePose (MediaPipe Pose, full model) on onnxruntime
  models_dir: ""              # "" = the models bundled with dipd (models/ and its NOTICE)
  detector_model: pose_detection.onnx
  landmark_model: pose_landmark_full.onnx
  min_detection_confidence: 0.5   # detector score to accept a person
  min_presence: 0.5           # pose-presence score to keep tracking; below: detect again
  min_arm_visibility: 0.5     # elbow and wrist visibility needed to build the triangle
  smoothing: true             # video mode: MediaPipe's landmark, visibility and ROI smoothing
  landmark_min_cutoff: 0.05   # One-Euro on the 33 landmarks (MediaPipe 0.10.14's values)
  landmark_beta: 80.0
  landmark_derivative_cutoff: 1.0
  visibility_alpha: 0.1       # low-pass on visibilities
  roi_min_cutoff: 0.01        # One-Euro on the two keypoints that place the next ROI
  roi_beta: 10.0
  roi_derivative_cutoff: 1.0
  runtime:
    # Preferred first; unavailable providers are skipped with a log line, CPU is the last
    # resort. On a Jetson: [TensorrtExecutionProvider, CUDAExecutionProvider, CPUExecutionProvider]
    providers: [CPUExecutionProvider]
    intra_op_threads: 2       # threads inside one operator (0 = onnxruntime decides)
    inter_op_threads: 1
    verify_hashes: true       # check each model's sha256 against models/NOTICE at load
    precision: fp32           # landmark model: fp32 or int8 (<name>.int8.onnx; docs/eval.md)
    tensorrt:                 # TensorrtExecutionProvider options, onnxruntime's names
      device_id: 0            #   (docs/jetson.md); used only when it is in providers
      trt_fp16_enable: false  # fp16 layers: faster on a Jetson (check with dipd eval)
      trt_engine_cache_enable: false  # build the engines once and keep them (needs the path)
      trt_engine_cache_path: ""       # e.g. /var/lib/dipd/trt-cache (the service's folder)
      trt_max_workspace_size: 0       # bytes for building an engine; 0 = onnxruntime's default
    cuda:                     # CUDAExecutionProvider options
      device_id: 0
      cudnn_conv_algo_search: EXHAUSTIVE  # or HEURISTIC / DEFAULT: a faster start
      gpu_mem_limit: 0        # bytes for onnxruntime's GPU arena; 0 = no limit

dip:                          # the paper's geometry (Edge & Sattar)
  arm: right                  # right (the paper's), left, or auto (more extended and visible)
  shape: perpendicular        # base across the forearm (measured better: docs/eval.md), or
                              # paper: the paper's vertical base
  scale_factor: 10.0          # sf in ext = w + sf·(w − e)
  half_width: 100.0           # c, px at reference_size
  apex_offset: 5.0            # εp, px at reference_size
  reference_size: [640, 480]  # c and εp scale with the frame diagonal relative to this

objects:                      # the object inside the triangle
  method: pointed             # pointed: keypoint clusters × the human pointing-error density
                              # (measured best on real scenes: docs/eval.md); sift: strongest
                              # keypoint (the paper); canny: longest contour
  candidates: clusters        # pointed: clusters (objects) or single keypoints
  cluster_radius: 0.8         # pointed: cluster size, in forearm lengths
  pointing_prior: true        # pointed: weight by how likely a human points that far off
  distance_prior: true        # pointed: also divide by the distance from the wrist
  exclude_body: true          # pointed: leave the diver's skeleton out of the search
  body_width: 0.45            # pointed: half-width of the excluded limbs, in forearms
  exclude_persons: true       # never pick a person: everyone the detector finds is masked out
  person_margin: 0.25         # margin around a person's face box and torso, in face sizes
  person_max_tiles: 4         # detector tiles over the area of interest (small people, crowds)
  person_min_score: 0.3       # detector score from which a detection is kept out
  contrast: true              # pointed: also weight by colour contrast with the surroundings
  contrast_radius: 0.4        # pointed: that square's half-side, in forearms
  colour_features: true       # pointed: SIFT on the opponent-colour channels too (an object
                              # that differs in hue, not brightness, has no grey features)
  haze_normalise: false       # pointed: SIFT on the crop equalised tile by tile (CLAHE)
  nearest_share: 0.75         # pointed: the nearest to the wrist of the candidates scoring at
                              # least this share of the best wins; 1 = the best wins
  min_score: 0.0              # pointed: a best score below this means "nothing there"
  exclusion_radius: 30.0      # px at reference_size: the diver's own hand around the wrist
  exclusion_forearm_ratio: 0.5  # ... and at least this fraction of the forearm length
  hand_reach: 0.5             # the disc goes on this many forearms past the wrist: what the
                              # hand holds is the diver too
  sift_box_size: 60.0         # px at reference_size: target box around the SIFT point
  sift_max_pixels: 25000      # larger crops are shrunk to this many pixels before SIFT (about
                              # 4× faster for a whole 640×480 triangle); 0 = full resolution
  sift_max_features: 0        # 0 = no cap
  sift_contrast_threshold: 0.04
  canny_low: 50.0
  canny_high: 150.0
  canny_blur: 5               # Gaussian kernel before Canny (odd; 0 or 1 = none)
  canny_min_length: 20.0      # px at reference_size: shorter contours are ignored

gate:                         # IDLE → POINTING: is a diver pointing?
  type: pose                  # pose: from the arm's pose; ssd: a pointing-diver detector model
  k: 3                        # open when k of the last n frames say pointing
  n: 5
  max_spread_deg: 20.0        # no object while the pointing direction spreads more (held point)
  pose:
    min_extension: 0.8        # arm straightness |w − s| / (|e − s| + |w − e|)
    min_forearm: 15.0         # px at 640×480
    min_away_from_body: 0.5   # wrist distance from the torso line, in shoulder widths
    max_angle_change: 0.35    # rad between frames to count as steady
  ssd:                        # the paper's onboard model is not public: bring your own
    model: ""                 # ONNX file
    layout: tf                # tf (TF Object Detection API) or torchvision
    input_width: 300
    input_height: 300
    channels_first: false     # NCHW (torchvision) instead of NHWC
    rgb: true
    input_dtype: float32      # float32 or uint8
    mean: [0.0, 0.0, 0.0]     # after scaling to [0, 1]
    std: [1.0, 1.0, 1.0]
    class_id: 1
    score_threshold: 0.5

tracker:                      # follows the confirmed target during APPROACH (docs/tracking.md)
  type: template              # template (start patch, scale search) | flow (optical flow) | camshift
  max_stale_frames: 0         # lost after this many byte-identical frames; 0: only reported
  template_scale_step: 1.04   # scales tried per frame: last ÷ step, last, last × step
  template_min_score: 0.5     # lost below this normalised cross-correlation
  template_search_margin: 1.0 # search this many box sides around the last box
  template_max_side: 48       # match downscaled so the template is at most this many pixels
  flow_max_points: 120
  flow_min_points: 8          # lost when fewer corners still agree
  flow_min_corner_strength: 0.0002  # weakest corner (min eigenvalue): flat patches are refused
  flow_min_kept_fraction: 0.25  # lost when fewer than this share survive one frame (covered)
  flow_max_fb_error_px: 1.0   # forward-backward flow check
  flow_ransac_px: 2.0
  flow_max_scale_step: 1.3    # lost when the box jumps in size by more than this in a frame
  flow_reseed_fraction: 0.5   # corners found afresh when fewer than this share remain
  hue_bins: 32                # camshift only from here on
  min_saturation: 40
  min_value: 30
  max_iterations: 10
  min_box_fraction: 0.25      # lost when the box shrinks below this share of its start area
  min_back_projection: 0.1    # lost when the box's mean back-projection falls below this

control:                      # PID per axis on normalised errors; outputs in [−1, 1]
  rate_hz: 20.0
  target_area_ratio: 0.15     # box area / image area that counts as arrived (at most 0.8)
  arrive_frames: 5
  progress_timeout_s: 8.0     # pushing this long without the box growing → neutral, IDLE
  progress_min_gain: 0.1      # ... growth of the box area that counts as progress
  progress_min_surge: 0.05    # ... surge above which the vehicle counts as pushing
  yaw:                        # (cx − W/2)/W; > 0 turns right
    kp: 1.2
    ki: 0.0
    kd: 0.1
    derivative_cutoff_hz: 5.0
    integral_limit: 0.5
    output_limit: 0.4
    deadband: 0.02
    slew_rate: 2.0            # largest change per second
  heave:                      # (cy − H/2)/H; > 0 moves down
    kp: 1.0
    ki: 0.0
    kd: 0.05
    derivative_cutoff_hz: 5.0
    integral_limit: 0.5
    output_limit: 0.4
    deadband: 0.02
    slew_rate: 2.0
  surge:                      # target_area_ratio − area ratio; forward while too far
    kp: 2.0
    ki: 0.1
    kd: 0.0
    derivative_cutoff_hz: 5.0
    integral_limit: 0.5
    output_limit: 0.3
    deadband: 0.0
    slew_rate: 2.0

camera:
  source: v4l2                # v4l2, file (video or image folder), sim, or script (tests)
  device: /dev/video0
  width: 640
  height: 480
  fps: 30.0
  fourcc: MJPG
  path: ""                    # source file: a video or a folder of images
  realtime: true              # source file: pace at fps
  loop: false
  reopen_backoff_s: 0.5       # a lost camera is reopened after 0.5 s, 1 s, 2 s … up to the max
  reopen_backoff_max_s: 5.0
  allow_simulated_with_real_link: false  # sim/script/file camera driving real thrusters: benches only
  sim_scene: buoy             # sim: buoy, or intruder (a second diver swims into the path)

link:                         # the thrusters
  type: mavlink               # the real LoCO: ArduSub on a Pixhawk. fake, serial, mavlink, can
  rate_hz: 20.0               # setpoints stream at this rate even when unchanged
  health_timeout_ms: 2500     # no reply for this long → neutral and reconnect (≥ 1500: mavlink)
  reconnect_backoff_s: 0.5
  state_file: ""              # did dipd arm the vehicle? for `dipd safe-stop` ("" = /run/dipd)
  serial:                     # a raw thruster board, docs/protocol.md
    port: /dev/ttyACM0
    baud: 115200
    board_timeout_ms: 500     # the board's own fall-back to neutral
  mavlink:
    port: /dev/ttyACM0
    baud: 115200
    system_id: 1
    component_id: 191         # MAV_COMP_ID_ONBOARD_COMPUTER: never the GCS's id
    override_system_id: 255   # = ArduSub's SYSID_MYGCS: it takes overrides only from its GCS id
    target_system: 1
    target_component: 1
    surge_channel: 5          # ArduSub: 3 throttle (heave), 4 yaw, 5 forward
    yaw_channel: 4
    heave_channel: 3
    pwm_neutral: 1500         # ArduSub's RCn_TRIM; 1450–1550 only
    pwm_range: 400            # 1100–1900 µs
    heartbeat_hz: 1.0
    pilot_timeout_s: 3.0      # ArduSub's FS_PILOT_TIMEOUT
    arm: false                # the pilot arms; dipd thrusts only while the heartbeat says armed
    allowed_modes: [19, 0, 2]  # MANUAL, STABILIZE, ALT_HOLD; a mode change ends an approach
    pilot_input_threshold: 0.1  # MANUAL_CONTROL stick deflection that is pilot input (< 0.5)
    pilot_holdoff_s: 10.0     # after a takeover: no mission until the sticks rest this long
    gcs_timeout_s: 2.5        # a ground station seen, then silent this long → the approach ends
    require_gcs: false        # true: never approach without a ground station (tethered)
  can:                        # DroneCAN uavcan.equipment.esc.RawCommand
    interface: socketcan
    channel: can0
    bitrate: 1000000
    node_id: 100
    esc_indices: [0, 1, 2]    # aft-left, aft-right, vertical
    esc_timeout_ms: 500       # the ESCs' own timeout to zero (their firmware setting)

mission:                      # the state machine
  pointing_timeout_s: 5.0
  object_timeout_s: 5.0
  confirm_k: 3                # the object is confirmed in k of n frames ...
  confirm_n: 5
  confirm_iou: 0.2            # ... with boxes overlapping the first candidate
  lost_timeout_s: 1.0         # track lost this long → neutral, IDLE
  max_approach_s: 120.0
  missions: 0                 # stop after this many missions (0 = run until stopped)
  duration_s: 0.0             # stop after this many seconds (0 = until stopped; run --duration)
  cancel_frames: 2            # both forearms raised above the head in this many frames: cancelled
  redirect_deg: 25.0          # TARGET: pointing this far elsewhere restarts the selection
  person_check_hz: 3.0        # APPROACH: how often the person detector looks at the path
  person_max_share: 0.04      # a person over the box or centre above this share: outcome person
  person_check_thread: true   # the check on a thread of its own: it never delays a setpoint

watchdog:                     # every watchdog ends in neutral thrust
  frame_timeout_ms: 400       # no frame → neutral, IDLE, camera reopened (< the board's failsafe)
  perception_deadline_ms: 300 # older observations are never used for control
  loop_overrun_ms: 10.0
  stream_timeout_ms: 250      # no setpoint tick this long → fault (< the board's failsafe,
                              # >= 1/link.rate_hz + 150 ms)
  frozen_frame_ms: 1500       # the same picture this long → camera fault: neutral, IDLE (0 = off)
  frozen_frame_diff: 0.02     # ... grey levels of mean difference that still count as the same

telemetry:
  log_level: info             # debug, info, warning, error
  path: ""                    # "" = none; a folder (e.g. /var/lib/dipd/telemetry/): one
                              # dipd-YYYYmmdd-HHMMSS.jsonl per run; FILE.jsonl: this run (an
                              # earlier one is renamed FILE-YYYYmmdd-HHMMSS.jsonl, kept)
  setpoint_every: 1

record:                       # mission recordings (MCAP: opens in Foxglove), docs/recording.md
  enabled: false              # also: dipd run --record DIR
  dir: /var/lib/dipd/recordings
  frame_rate: 2.0             # camera frames per second kept (JPEG)
  jpeg_quality: 80

debug_view:                   # live page: overlay video, state, setpoints (docs/webview.md)
  enabled: false
  address: 127.0.0.1          # loopback; the tether network only when you mean it
  port: 8080
  max_fps: 10.0               # frames for the page are dropped, never queued
  jpeg_quality: 70
  max_clients: 8              # pages and streams at once; more are answered 503
  request_timeout_s: 5.0      # a request must arrive whole in this time
  allowed_hosts: []           # names besides IP addresses and localhost (DNS rebinding)
  token: ""                   # set one to require /?token=... (then a cookie)

foxglove:                     # live Foxglove WebSocket (pip install 'dipd[foxglove]'; docs/webview.md)
  enabled: false
  address: 127.0.0.1          # loopback, like the debug view
  port: 8765
  allowed_hosts: []           # names it may be reached by besides IP addresses and localhost
  allowed_origins: [https://app.foxglove.dev]  # pages that may open it besides its own address
  frame_rate: 5.0             # camera frames per second sent, newest only
  jpeg_quality: 70
