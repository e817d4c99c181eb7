# A Crazyswarm2 crazyflies.yaml for configs/fly/triangle.toml, as `repro fly --robots` reads it
# (docs/hardware.md). Each enabled robot's UAV is the scenario UAV whose initial position is above its
# initial_position (within 0.25 m in x-y); battery.voltage_warning is its take-off floor. The toolkit's
# own keys (mass_kg, thrust_coeffs, hover_trim, yaw_rate_sign, uav) go under `repro:`; Crazyswarm2 ignores them.
robots:
  cf1:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E701
    initial_position: [-1.0, 0.5, 0.0]
    type: cf21
    repro:
      mass_kg: 0.034
      yaw_rate_sign: -1.0
  cf2:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E702
    initial_position: [-1.0, 0.0, 0.0]
    type: cf21
  cf3:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E703
    initial_position: [-1.0, -0.5, 0.0]
    type: cf21
  cf4:
    enabled: false
    uri: radio://0/80/2M/E7E7E7E704
    initial_position: [0.0, 0.0, 0.0]
    type: cf21

robot_types:
  cf21:
    motion_capture:
      enabled: true
      marker: default_single_marker
      dynamics: default
    big_quad: false
    battery:
      voltage_warning: 3.8  # V
      voltage_critical: 3.7 # V

all:
  firmware_params:
    stabilizer:
      estimator: 2 # 1: complementary, 2: kalman
      controller: 1 # 1: PID, 2: mellinger
