# headloc-monitor configuration for one workcell (docs/monitor.md lists every key).
# Paths are relative to this file. Unknown keys are errors, so a typo never goes unnoticed.
rig: rig.yml                       # from headloc-calibrate; must have floor_plane (or set it below)
skin_model: skin_default.yml       # models/skin_default.yml, or one from headloc-train-skin
background: background.yml         # written by --learn-background from the EMPTY cell
hazard: [0.0, 1.66, 1.65]          # metres, left rectified camera frame: the robot's working point
# floor_plane: [0, -0.94, 0.34, 2.3]  # n.x + d = 0, n up towards the camera (d > 0: the camera's
#                                     # height above the floor); overrides the rig's floor_plane

zones:                             # floor-plane distance from the hazard to a person
  - {name: approach, kind: warning, distance_m: 3.0}
  - {name: near, kind: slow, distance_m: 2.2}
  - {name: danger, kind: stop, distance_m: 1.6}   # at least S of --print-iso13855 (1.52 m), or
                                                  # the monitor refuses to start
# A zone may be a box instead of a disc, in the hazard's floor frame (x: the camera's image-right
# direction on the floor, y: away from the camera; origin under the hazard; docs/monitor.md),
# inside every less strict zone:
#  - {name: danger, kind: stop, box: {x: [-1.2, 1.2], y: [-1.2, 1.4]}}   # corners within 2.2 m

hold_time_s: 1.0                   # a zone must stay clear this long before relaxing
restart_interlock: true            # leaving STOP/FAULT needs a reset (Modbus coil 8)
allow_short_stop_zone: false       # true: a stop zone shorter than S only warns (tests only)
# What the cameras see of the stop zone is checked at start-up (docs/commissioning.md, "The
# coverage map"; headloc-monitor --print-coverage): a stop zone with more than this share of its
# floor unseen at 1.0 m above it refuses to start. The defaults:
# coverage: {max_uncovered_stop_share: 0.05, warn_only: false}

faults:
  frame_deadline_ms: 250           # no new frame for this long = FAULT (at most 5000)
  max_skew_ms: 15                  # left/right capture time difference
  max_processing_ms: 100           # one frame slower than this = FAULT
  watchdog_ms: 500                 # pipeline thread silent this long = FAULT (>= frame_deadline_ms)
  min_disparity_coverage: 0.02     # share of measured disparities

presence:
  min_volume_m3: 0.06              # foreground volume that is a person even without a face
  learn_frames: 30

heads:                             # the head search (docs/head.md); all optional
  score_threshold: 0.34
  min_below_fill: 0.4              # body test: 0 = off (hand-set cuts only; the default
                                   # decision is the learned verifier, docs/head.md)
  max_level_share: 0.012           # level-surface test: 1 = off (heads beside a machine top)
  centre_front_window_m: 0.15      # head centre from its front surface, m (0 = whole slice)

iso13855:
  machine_stop_time_ms: 300        # from the robot's data sheet / a stop-time measurement
  monitor_response_time_ms: 120    # measured (docs/monitor.md, "Response time")
  intrusion_distance_mm: 850

# Dynamic separation (ISO/TS 15066, docs/safety.md): STOP nearer than S_p, SLOW within
# slow_margin_m beyond it, on top of the fixed zones (the stricter wins). The PLC writes the
# robot's speed (mm/s) and a heartbeat into Modbus holding registers 10 and 11 (outputs.modbus);
# a missing or stale speed counts as robot_max_speed_mps. Absent: the fixed zones alone.
# separation:
#   reaction_time_s: 0.25          # T_r: monitor response (>= iso13855) + robot controller
#   stopping_time_s: 0.3           # T_s at the maximum speed (ISO 10218-1 annex B)
#   stopping_distance_m: 0.25      # s_max at the maximum speed
#   robot_max_speed_mps: 1.5       # v_max
#   speed_timeout_s: 0.2           # the heartbeat (register 11) must change within this

outputs:
  mqtt: {host: 127.0.0.1, port: 1883, topic_prefix: plant1/cell1, qos: 1}
  # A broker on another host: TLS (the broker's certificate is always verified, host name included)
  # and a user whose password lives in its own file (mode 0600, not committed with this one):
  # mqtt:
  #   host: broker.plant1.example
  #   port: 8883
  #   topic_prefix: plant1/cell1
  #   username: headloc-cell1
  #   password_file: /etc/headloc/mqtt.password   # first line = the password
  #   tls: {ca_file: /etc/headloc/mqtt-ca.crt, cert_file: cell1.crt, key_file: cell1.key}
  modbus: {bind_address: 127.0.0.1, port: 1502}    # another address needs allow_remote: true
