# Parameters of the digital twin (SI units). Design values of the five uncertain
# parameters come from tensegrity_msgs_py.parameters.UNCERTAIN; change them here or at
# run time with `ros2 param set`. Physical parameters take effect at the next ~/reset.
/**:
  ros__parameters:
    tendon_stiffness: 104.0        # N/m
    initial_prestress: 6.49735     # N  (tendon force at the reference state)
    equivalent_node_mass: 0.0345   # kg
    actuation_factor: 1.0          # -
    slope: 0.0872664626            # rad (5 deg)
    slope_direction: 0.0           # rad, downhill direction in the ground plane
    payload_mode: body             # body | lumped
    start_face: TC-6
    real_time_factor: 1.0          # 0 = as fast as possible
    publish_rate: 50.0             # Hz of sim time
    marker_rate: 10.0              # Hz of sim time
