# shift_weight (scenarios/shift_weight.yaml) with one pose task: the right wrist reaches a point about 4 cm from
# where the import plan puts it at the end of phase 1 (the tests of pipeline/sip/tasks.py and the audit's
# task_pose family, tests/test_tasks.py). Shift the weight onto the left foot, lift the right foot and put it back
# (3 phases, feet only, floor only). Units: m, rad, s. Frames: world z up, floor top at z = 0, the robot
# starts at the origin facing +x. Field reference: pipeline/scenario/schema.py and scenarios/sit_on_chair.yaml.

name: shift_weight_reach            # scenario name
description: >-                     # one paragraph, the first line is shown by `mcsip check`
  HRP-2 shifts its weight onto the left foot, lifts the right foot and puts it back at the same place; its right
  wrist reaches a point when the right foot touches down again.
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

tasks:                              # name -> a robot frame reaches a target position at an instant
  reach:
    frame: r_wrist                  # a robot surface or frame (robots/hrp2)
    at: {phase: 1, fraction: 1.0}   # the end of phase 1 (the right foot touches down)
    position: [0.08, -0.27, 0.74]   # [m] world; the import plan has [0.053, -0.292, 0.717] there
    tolerance: 0.005                # [m] each coordinate within +- this
