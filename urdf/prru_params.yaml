# Default geometry of the 3-PRRU (an assumption of this project: the reference prototype's
# dimensions are not published in our sources). Lengths in m, angles in degrees.
rail_radius: 0.30               # radius of the circle of the three vertical rails
rail_azimuths_deg: [90, 210, 330]
rail_height: 0.0                # height of the carriage (R1 axis) at actuator position 0
link1_length: 0.25              # R1 -> R2
link2_length: 0.25              # R2 -> U centre
link1_angle_deg: 60.0           # home direction of link R1->R2 in the limb plane (0 = radial outward, 90 = up)
link2_angle_deg: 135.0          # home direction of link R2->U centre
u_tilt_deg: 60.0                # R3 axis = radial direction turned up by this angle about the tangent;
                                # R4 is perpendicular to R3 and to the tangent (fixed in the platform)
actuator_lower: -0.1            # actuator travel around home [m]
actuator_upper: 0.1
passive_limit: 3.0              # |passive joint angle| limit [rad]
