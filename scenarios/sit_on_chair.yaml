# HRP-2 sits on a chair (Lengagne et al. 2013, Section 6.1): from half-sitting, both hands lean on a table in
# front while the feet step back toward a chair behind, then the waist sits down. 13 phases, feet and waist
# contacts fully defined, wrist contacts partially defined ("anywhere on the table top").
# Units: m, rad, s. World: z up, floor top at z = 0; the robot starts at the origin facing +x (table at +x,
# chair at -x). Poses: xyz [m] of the primitive's centre (or of the contact surface frame), rpy [rad] with
# R = Rz(yaw) Ry(pitch) Rx(roll). Field reference: pipeline/scenario/schema.py.
#
# The table and chair dimensions are not published in the paper: every dimension below is CHOSEN (ordinary
# furniture sizes), as are the foot placements and the seat target. They were chosen with a throw-away static
# IK on robots/hrp2/params.yaml so that every phase's contact set and every stance has a posture within the
# joint limits, clear of all pairs by the margin, with the CoM over the contact points: with the seat top at
# 0.42 m HRP-2 can only sit on the front of the seat (thigh capsules clear the seat edge), the feet 0.23 m in
# front of the waist, so the chair's front edge is 0.35 m behind the start and each step is 0.10 m. The
# import stage tunes the exact targets.

name: sit_on_chair                  # scenario name
description: >-                     # the first line is shown by `mcsip check`
  HRP-2 leans on a table with its wrists, steps back toward a chair and sits down (13 contact phases,
  after Lengagne et al. 2013, Section 6.1).
robot: hrp2                         # robots/hrp2/params.yaml

environment:                        # rigid primitives (at most 100); pose = the centre; friction = Coulomb mu [-]
  floor:
    shape: box                      # size = full extents [m]
    size: [6.0, 6.0, 0.1]
    pose: {xyz: [0.0, 0.0, -0.05], rpy: [0.0, 0.0, 0.0]}     # top face at z = 0
    friction: 0.7
  # Table (chosen): top 0.60 deep x 1.20 wide x 0.03 thick, top face at z = 0.72, front edge at x = 0.22.
  table_top:
    shape: box
    size: [0.60, 1.20, 0.03]
    pose: {xyz: [0.52, 0.0, 0.705], rpy: [0.0, 0.0, 0.0]}    # x 0.22..0.82, y -0.6..0.6, z 0.69..0.72
    friction: 0.6
  table_leg_fl:                     # front left leg (front = the robot's side), 0.05 square, floor to top
    shape: box
    size: [0.05, 0.05, 0.69]
    pose: {xyz: [0.255, 0.565, 0.345], rpy: [0.0, 0.0, 0.0]}
    friction: 0.6
  table_leg_fr:                     # front right leg
    shape: box
    size: [0.05, 0.05, 0.69]
    pose: {xyz: [0.255, -0.565, 0.345], rpy: [0.0, 0.0, 0.0]}
    friction: 0.6
  table_leg_bl:                     # back left leg
    shape: box
    size: [0.05, 0.05, 0.69]
    pose: {xyz: [0.785, 0.565, 0.345], rpy: [0.0, 0.0, 0.0]}
    friction: 0.6
  table_leg_br:                     # back right leg
    shape: box
    size: [0.05, 0.05, 0.69]
    pose: {xyz: [0.785, -0.565, 0.345], rpy: [0.0, 0.0, 0.0]}
    friction: 0.6
  # Chair (chosen): seat 0.40 deep x 0.44 wide x 0.04 thick, top face at z = 0.42, front edge at x = -0.35;
  # backrest 0.45 high on the rear edge; 4 round legs under the seat corners.
  chair_seat:
    shape: box
    size: [0.40, 0.44, 0.04]
    pose: {xyz: [-0.55, 0.0, 0.40], rpy: [0.0, 0.0, 0.0]}    # x -0.75..-0.35, y -0.22..0.22, z 0.38..0.42
    friction: 0.6
  chair_back:
    shape: box
    size: [0.03, 0.44, 0.45]
    pose: {xyz: [-0.735, 0.0, 0.645], rpy: [0.0, 0.0, 0.0]}  # z 0.42..0.87, on the seat's rear edge
    friction: 0.6
  chair_leg_fl:                     # front left leg (front = toward the table)
    shape: cylinder                 # radius, length along the body z axis [m]
    radius: 0.015
    length: 0.38
    pose: {xyz: [-0.37, 0.20, 0.19], rpy: [0.0, 0.0, 0.0]}    # floor to the seat underside
    friction: 0.6
  chair_leg_fr:                     # front right leg
    shape: cylinder
    radius: 0.015
    length: 0.38
    pose: {xyz: [-0.37, -0.20, 0.19], rpy: [0.0, 0.0, 0.0]}
    friction: 0.6
  chair_leg_bl:                     # back left leg
    shape: cylinder
    radius: 0.015
    length: 0.38
    pose: {xyz: [-0.73, 0.20, 0.19], rpy: [0.0, 0.0, 0.0]}
    friction: 0.6
  chair_leg_br:                     # back right leg
    shape: cylinder
    radius: 0.015
    length: 0.38
    pose: {xyz: [-0.73, -0.20, 0.19], rpy: [0.0, 0.0, 0.0]}
    friction: 0.6

# Contacts: one name = one physical contact over consecutive phases. target = pose of the robot surface
# frame in the world (its z axis along the environment's outward normal). Defaults: planar contacts have
# all six components fixed; point contacts have x, y, z fixed and free rotations. alpha = tangential force
# weight (App. A, 1000 in the paper); friction defaults to the environment body's. `mcsip check` verifies the
# fixed components: a planar surface on a face of its body (a point pad's sphere touching it) within 1 mm and
# inside the face's edges; fixed targets held together within the robot's reach (the link lengths between them).
contacts:
  LF0:                              # left foot at the start (half-sitting placement), fully defined
    surface: l_sole                 # robot contact surface (robots.robot_info(hrp2).surfaces)
    env: floor                      # environment body touched
    target: {xyz: [0.0245, 0.105, 0.0], rpy: [0.0, 0.0, 0.0]}   # sole centre on the floor top, flat
    # also possible: fixed / constant (pose components), friction (mu), type (planar/edge/point), alpha
  RF0:                              # right foot at the start
    surface: r_sole
    env: floor
    target: {xyz: [0.0245, -0.105, 0.0], rpy: [0.0, 0.0, 0.0]}
  LW:                               # left wrist pad on the table top, anywhere: only z is imposed
    surface: l_wrist
    env: table_top
    target: {xyz: [0.28, 0.28, 0.76], rpy: [0.0, 0.0, 0.0]}  # z = table top 0.72 + pad radius 0.04; x, y a guess
    fixed: [z]                      # kappa = 1
    constant: [x, y]                # kappa = 0: found by the optimizer, constant while touching
  RW:                               # right wrist pad on the table top
    surface: r_wrist
    env: table_top
    target: {xyz: [0.28, -0.28, 0.76], rpy: [0.0, 0.0, 0.0]}
    fixed: [z]
    constant: [x, y]
  RF1:                              # right foot, first step back
    surface: r_sole
    env: floor
    target: {xyz: [-0.0755, -0.105, 0.0], rpy: [0.0, 0.0, 0.0]}
  LF1:                              # left foot, first step back
    surface: l_sole
    env: floor
    target: {xyz: [-0.0755, 0.105, 0.0], rpy: [0.0, 0.0, 0.0]}
  RF2:                              # right foot, second step back (final placement)
    surface: r_sole
    env: floor
    target: {xyz: [-0.1755, -0.105, 0.0], rpy: [0.0, 0.0, 0.0]}
  LF2:                              # left foot, second step back (final placement)
    surface: l_sole
    env: floor
    target: {xyz: [-0.1755, 0.105, 0.0], rpy: [0.0, 0.0, 0.0]}
  SEAT:                             # waist underside on the chair seat, fully defined
    surface: seat
    env: chair_seat
    target: {xyz: [-0.435, 0.0, 0.42], rpy: [0.0, 0.0, 0.0]} # waist at x -0.405: seat frame 0.03 behind, 0.115 below it

# Phases in time order (paper numbering 1..13 in the comments, indices 0..12 in messages).
# No durations: the import stage times each phase with TOPP-RA (a `duration: S` here would win).
phases:                             # at most 100
  - {contacts: [LF0, RF0]}                 # 1: half-sitting
  - {contacts: [LF0, RF0, LW]}             # 2: left wrist on the table
  - {contacts: [LF0, LW]}                  # 3: right foot swings back
  - {contacts: [LF0, RF1, LW]}             # 4
  - {contacts: [LF0, RF1, LW, RW]}         # 5: right wrist on the table
  - {contacts: [RF1, LW, RW]}              # 6: left foot swings back
  - {contacts: [LF1, RF1, LW, RW]}         # 7
  - {contacts: [LF1, LW, RW]}              # 8: right foot swings back again
  - {contacts: [LF1, RF2, LW, RW]}         # 9
  - {contacts: [RF2, LW, RW]}              # 10: left foot swings back again
  - {contacts: [LF2, RF2, LW, RW]}         # 11
  - {contacts: [LF2, RF2, LW]}             # 12: right wrist released
  - {contacts: [LF2, RF2, LW, SEAT]}       # 13: sitting

# Half-sitting, except the wrist pitch (CHOSEN; the wrists are constant joints, so this is their value over the
# whole motion): the hands bent up by 1.2 rad so that they clear the table while the wrist pads rest on it.
initial_posture:                    # joint -> angle [rad] overriding half-sitting (or just: half_sitting)
  RARM_JOINT5: -1.2
  LARM_JOINT5: -1.2

collision:
  margin: 0.01                      # epsilon [m]: every distance stays >= margin
  pairs:                            # at most 500 in all
    # 38 robot-environment pairs [robot body, environment body]. A pair is skipped in the phases where that
    # body's surface touches that body (foot-floor while standing on it, wrist pad-table while leaning on it,
    # waist-chair_seat when sitting); the hands and forearms are always kept out of the table. The paper has
    # 70 pairs in all; the two wrist pads are ours (robots/hrp2/params.yaml).
    robot_environment:
      - [r_foot, floor]             # swing feet above the floor
      - [l_foot, floor]
      - [r_hand, table_top]         # arms on and above the table
      - [l_hand, table_top]
      - [r_wrist_pad, table_top]    # the wrist pads above the table until they touch it
      - [l_wrist_pad, table_top]
      - [r_forearm, table_top]
      - [l_forearm, table_top]
      - [r_upper_arm, table_top]
      - [l_upper_arm, table_top]
      - [torso, table_top]          # leaning forward over the table
      - [head, table_top]
      - [waist, table_top]
      - [r_thigh, table_top]        # knees under the table edge
      - [l_thigh, table_top]
      - [r_shank, table_leg_fr]     # legs near the table's front legs
      - [l_shank, table_leg_fl]
      - [r_foot, table_leg_fr]
      - [l_foot, table_leg_fl]
      - [waist, chair_seat]         # the hips do not touch the chair before the last phase
      - [r_thigh, chair_seat]
      - [l_thigh, chair_seat]
      - [r_shank, chair_seat]
      - [l_shank, chair_seat]
      - [r_hand, chair_seat]        # the released right arm beside the seat
      - [l_hand, chair_seat]
      - [r_forearm, chair_seat]
      - [l_forearm, chair_seat]
      - [waist, chair_back]         # the backrest behind the hips and the torso
      - [torso, chair_back]
      - [r_upper_arm, chair_back]
      - [l_upper_arm, chair_back]
      - [r_hand, chair_back]
      - [l_hand, chair_back]
      - [r_shank, chair_leg_fr]     # legs stepping back near the chair's front legs
      - [l_shank, chair_leg_fl]
      - [r_foot, chair_leg_fr]
      - [l_foot, chair_leg_fl]
    # 34 self-collision pairs (no adjacent bodies: robot_info(hrp2).adjacent_pairs).
    self:
      - [r_foot, l_foot]            # left-right legs
      - [r_shank, l_shank]
      - [r_thigh, l_thigh]
      - [r_foot, l_shank]           # a foot against the other leg while stepping
      - [l_foot, r_shank]
      - [r_thigh, l_shank]
      - [l_thigh, r_shank]
      - [r_hand, torso]             # hands and forearms against the trunk
      - [l_hand, torso]
      - [r_hand, waist]
      - [l_hand, waist]
      - [r_forearm, torso]
      - [l_forearm, torso]
      - [r_forearm, waist]
      - [l_forearm, waist]
      - [r_upper_arm, waist]
      - [l_upper_arm, waist]
      - [r_hand, r_thigh]           # hands and forearms against the legs
      - [l_hand, l_thigh]
      - [r_forearm, r_thigh]
      - [l_forearm, l_thigh]
      - [r_hand, r_shank]
      - [l_hand, l_shank]
      - [r_hand, head]              # arms against the head
      - [l_hand, head]
      - [r_forearm, head]
      - [l_forearm, head]
      - [r_hand, l_hand]            # arm against arm
      - [r_forearm, l_forearm]
      - [r_hand, l_forearm]
      - [l_hand, r_forearm]
      - [r_thigh, torso]            # thighs against the trunk leaning forward
      - [l_thigh, torso]
      - [r_upper_arm, r_thigh]

# The problem's size grows with phases x intervals x (poly_order + 1) x pairs: `mcsip check` prints the estimate
# (variables, rows, Jacobian nonzeros, memory) and refuses more than 75 % of the memory (pipeline/scenario/problem_size.py).
sip:
  intervals_per_phase: 6            # time intervals per phase (paper: 6; 1..50)
  poly_order: 5                     # n, polynomial approximation order of the constraints (paper: 5; 1..12)
  equality_order: 2                 # Ne, order for the equality (contact) constraints (0..poly_order)
  collision_samples: 5              # coarse samples per interval before the golden-section search (2..50)
  activation_distance: 0.05         # [m] pairs farther than this are not constraints
  load_transfer: linear             # forces continuous in time, every contact's share of the load linear over
                                    # each phase: a new contact picks its load up over its first phase, a released
                                    # one hands it over during its last, at a steady rate (continuous alone does not
                                    # bound how fast a share moves inside a phase; free: the paper's beta per phase,
                                    # forces may jump at a boundary; pipeline/scenario/schema.py)

cost:                               # eq. 6.1: a int sum tau^2 dt + b int sum jerk^2 dt + c T (paper values)
  torque: 1.0e-2                    # a
  jerk: 1.0e-5                      # b
  duration: 4.0                     # c [1/s]

# Held at their initial value: head, wrists and grippers (paper: they do not matter for balance).
constant_joints: [HEAD_JOINT0, HEAD_JOINT1, RARM_JOINT4, RARM_JOINT5, RARM_JOINT6, LARM_JOINT4, LARM_JOINT5,
                  LARM_JOINT6]

duration_bounds: [0.5, 5.0]         # [min, max] of every phase duration [s], max <= 60. At least 0.5 s: the
                                    # cost's duration term pushed 7 of 13 phases to a 0.2 s bound, every load
                                    # transfer and the seat's pickup in 0.2 s (the paper's authors slowed such
                                    # first solutions down, Section 6.3; its 13 phases average 0.9 s)

# While a contact holds, each of its fixed and constant components moves slower than this, touchdowns included
# (1 mm/s, 1 mrad/s; the default if omitted): a surface still moving in contact is an impact or a slide that the
# rigid-contact plan does not model. The SIP bounds it over every interval; the audit's contact_velocity family
# checks the true rate at 1 kHz (allowing the polynomial approximation error on top, as for the positions).
contact_velocity_limit: [0.001, 0.001]   # [linear m/s, angular rad/s]
