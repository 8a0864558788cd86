# Parameters of the digital twin (SI units), generated from
# tensegrity_sim.config.SIM_SETTINGS (`make docs`): change them here or at run time
# with `ros2 param set`. Physical parameters take effect at the next ~/reset.
/**:
  ros__parameters:
    tendon_stiffness: 104.0               # axial stiffness of a rubber-rope tendon; (0, 100000] N/m
    initial_prestress: 6.497346662472527  # tendon force at the reference state (struts 200 mm, tendons 122.47 mm); (0, 12.7373) N
    equivalent_node_mass: 0.0345          # mass of each of the 12 node bodies: half a strut assembly (65.0 g / 2) plus half of its four tendons (4 x 1.0 g / 2) = 34.5 g; (0, 1] kg
    actuation_factor: 1.0                 # multiplies every commanded actuation, i.e. the deviation of the target length from 200 mm; [0, 3]
    slope: 0.08726646259971647            # ground slope angle; [0, 0.523599] rad
    slope_direction: 0.0                  # direction the ground falls towards, in the ground frame; [-3.14159, 3.14159] rad
    payload_mode: body                    # where the control box is: a body hung on ropes, or lumped into the nodes; one of body, lumped
    start_face: TC-6                      # face ~/reset places the robot on
    real_time_factor: 1.0                 # sim speed against wall time (0 = as fast as possible); [0, 1000]
    publish_rate: 50.0                    # state publication rate, in sim time; [1, 1000] Hz
    marker_rate: 10.0                     # marker publication rate, in sim time (0 = off); [0, 100] Hz
