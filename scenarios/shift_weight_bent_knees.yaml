# shift_weight with both knees kept bent (>= 0.5 rad) and replayed under the contact-force admittance with the
# planned torques fed forward: the scenario whose plan the simulated robot executes as planned (issue 17's
# fidelity verdict passes). Everything else is shift_weight's (scenarios/shift_weight.yaml, the comments there);
# why the knees and the controller: docs/decisions.md (2026-12-17 bent knees; 2026-12-22 session 13). Units: m,
# rad, s.

name: shift_weight_bent_knees      # scenario name
description: >-                     # one paragraph, the first line is shown by `mcsip check`
  HRP-2 shifts its weight onto the left foot, lifts the right foot and puts it back, knees bent, replayed under the admittance.
robot: hrp2                         # robots/hrp2/params.yaml

environment:                        # rigid primitives; pose = the primitive's centre
  floor:
    shape: box                      # box: size = full extents [m]
    size: [4.0, 4.0, 0.1]           # large slab
    pose: {xyz: [0.0, 0.0, -0.05], rpy: [0.0, 0.0, 0.0]}   # top face at z = 0
    friction: 0.7                   # Coulomb mu [-]

contacts:                           # name -> one physical contact, over consecutive phases
  LF0:                              # left foot, half-sitting placement
    surface: l_sole                 # planar: all six components fixed by default
    env: floor
    target: {xyz: [0.0245, 0.105, 0.0], rpy: [0.0, 0.0, 0.0]}   # half-sitting sole centre, flat
  RF0:                              # right foot, half-sitting placement
    surface: r_sole
    env: floor
    target: {xyz: [0.0245, -0.105, 0.0], rpy: [0.0, 0.0, 0.0]}
  RF1:                              # right foot put back at the same place: a new physical contact
    surface: r_sole
    env: floor
    target: {xyz: [0.0245, -0.105, 0.0], rpy: [0.0, 0.0, 0.0]}

phases:                             # in time order; duration = initial guess [s]
  - {contacts: [LF0, RF0]}                      # 0: double support, weight moves to the left foot (timed by TOPP-RA)
  - {contacts: [LF0], duration: 1.0}            # 1: right foot lifted and put back
  - {contacts: [LF0, RF1]}                      # 2: double support again (timed by TOPP-RA)

initial_posture: half_sitting       # or a mapping joint -> angle [rad] overriding half-sitting

collision:
  margin: 0.01                      # epsilon [m]: every distance stays >= margin
  pairs:
    robot_environment:              # [robot body, environment body]; skipped while that body touches it
      - [r_foot, floor]             # the swing foot stays above the floor
    self:                           # [robot body, robot body], never adjacent ones
      - [r_foot, l_foot]
      - [r_shank, l_shank]
      - [r_hand, r_thigh]
      - [l_hand, l_thigh]

sip:
  intervals_per_phase: 3            # fewer than the paper's 6: fast tests
  poly_order: 5                     # n, polynomial approximation order of the constraints
  equality_order: 2                 # Ne, order for the equality (contact) constraints
  collision_samples: 5              # coarse samples per interval before the golden-section search
  activation_distance: 0.05         # [m] pairs farther than this are not constraints

cost:                               # eq. 6.1: a int tau^2 + b int jerk^2 + c T
  torque: 1.0e-2                    # a
  jerk: 1.0e-5                      # b
  duration: 4.0                     # c [1/s]

constant_joints: [HEAD_JOINT0, HEAD_JOINT1, RARM_JOINT6, LARM_JOINT6]   # head and grippers stay still

duration_bounds: [0.3, 3.0]         # [min, max] of every phase duration [s]

joint_bounds:                       # [rad], null keeps the robot's limit
  RLEG_JOINT3: [0.5, null]          # both knees bent 0.5 rad or more (half-sitting: 0.87): a straight knee is a
  LLEG_JOINT3: [0.5, null]          # singularity where no controller can take up the ankle bushes' compression

replay:                             # the MuJoCo replay's controller, and so the fidelity verdict's
  controller: admittance            # joint PD + contact-force admittance of HRP-2-class stabilizers
  feedforward: true                 # the planned joint torques added to the PD law
