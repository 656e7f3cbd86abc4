# shift_weight (scenarios/shift_weight.yaml) with a ball on the floor in front of the right foot and collision
# pairs naming it: the test fixture of the `sphere` environment shape (tests/test_scenario.py, test_collision.py,
# test_simulate.py). Units: m, rad, s. Field reference: pipeline/scenario/schema.py.

name: shift_weight_ball             # scenario name
description: >-                     # one paragraph, the first line is shown by `mcsip check`
  HRP-2 shifts its weight onto the left foot, lifts the right foot and puts it back at the same place.
robot: hrp2                         # robots/hrp2/params.yaml

environment:                        # rigid primitives; pose = the primitive's centre
  floor:
    shape: box                      # box: size = full extents [m]
    size: [4.0, 4.0, 0.1]           # large slab
    pose: {xyz: [0.0, 0.0, -0.05], rpy: [0.0, 0.0, 0.0]}   # top face at z = 0
    friction: 0.7                   # Coulomb mu [-]
  ball:
    shape: sphere                   # sphere: radius [m] only
    radius: 0.15
    pose: {xyz: [0.45, -0.25, 0.15]}   # resting on the floor, in front of the right foot
    friction: 0.5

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
      - [r_foot, ball]              # the swing foot, shank and hand keep off the ball
      - [r_shank, ball]
      - [r_hand, ball]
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
