# HRP-2 (hrp2_14) parameter file: the ONE source from which robots/ generates the URDF (Pinocchio) and the
# MJCF (MuJoCo). Every figure cites a source tag of shared/hrp2/FACTS.md (S1..S9, K04, L13) or says
# `estimated` with the reasoning. Lengths [m], angles [deg] unless named *_rad, masses [kg].
#
# Conventions
# - All link frames are parallel to the waist frame in the zero configuration (x forward, y left, z up), so
#   every joint axis is a unit axis of its frame. `xyz` is the joint origin in the parent link frame.
# - Only the right limbs are written; the left ones are their mirror images through the sagittal plane:
#   y -> -y for offsets, CoMs and geometry, and the limits of roll (x) and yaw (z) joints become
#   (-upper, -lower) [S1: "the left side mirrors roll and yaw"]. Names swap R->L, r_->l_.
# - Link inertias are estimated as solid primitives of the link's mass (`inertia: {box: [sx, sy, sz]}` full
#   extents, or `{cylinder: [radius, length]}` along z), about the link CoM; the whole-body inertia they give
#   in half-sitting is checked against S8 in tests/test_robot_model.py.
# - Torque limits are not published [FACTS]. estimated: peak motor torque x gear ratio [S2] x 0.7 efficiency,
#   with the motor class guessed from the joint's role (HRP-2 uses 150 W motors in the legs' pitch joints, 90 W
#   elsewhere; peak torques 1.4 N.m and 0.6 N.m at the motor): e.g. knee 1.4*200*0.7 = 196 -> 196 N.m. The
#   seed paper's Fig. 6 knee torques (tens of N.m while sitting) stay well inside.

name: hrp2
total_mass_published: 56.87        # S9 sum (S6: 56.868; K04 documentation: 58)
height_published: 1.539            # K04, standing with straight legs

root:
  link: BODY                       # the waist; the free-flyer is added at load
  mass: 15.03                      # S9
  com: [-0.018, 0.0, 0.12]          # estimated: computers and batteries above the hip axis; with the torso CoM it gives the half-sitting CoM of S8
  inertia: {box: [0.24, 0.30, 0.22]}  # estimated

# The sole plate under each ankle, behind the rubber bush (passive in the flexible MJCF, welded elsewhere).
bush:
  parent: RLEG_LINK5               # mirrored for the left foot
  link: RLEG_SOLE                  # the sole plate (mirrored: LLEG_SOLE)
  xyz: [0.0, 0.0, -0.085]          # estimated: bush 20 mm above the sole, under the ankle axis
  mass: 0.30                       # estimated: taken out of the 1.639 kg foot of S9 (plate + rubber)
  com: [0.015, -0.010, -0.010]     # estimated: plate centre
  inertia: {box: [0.2172, 0.138, 0.02]}   # sole size S3
  stiffness_linear: 40000.0        # N/m, S6, S7
  damping_linear: 600.0            # N.s/m, S6, S7
  stiffness_angular: 600.0         # N.m/rad per foot, roll and pitch, S6, S7
  damping_angular: 60.0            # N.m.s/rad, S6, S7
  range_linear: [-0.02, 0.02]      # estimated: rubber travel
  range_angular_deg: [-10, 10]     # estimated

# Kinematic chains, in the Stack-of-Tasks joint order [S1]. Each joint: name, parent link, origin, axis,
# position limits [deg, S1], velocity limit [deg/s, S2b], torque limit [N.m, estimated as above], gear ratio
# [S2] and its child link (mass [S9], CoM, inertia primitive).
chains:
  - name: right_leg
    mirror: left_leg
    joints:
      - {joint: RLEG_JOINT0, parent: BODY, xyz: [0.0, -0.095, 0.0], axis: z,   # hip centre offset, hrp2 reduced script; hip pitch axis at waist height [FACTS check]
         limits: [-45, 30], velocity: 200, gear: 384,
         torque: 161,                # 0.6 * 384 * 0.7
         link: RLEG_LINK0, mass: 1.235, com: [0.0, 0.0, 0.04], inertia: {box: [0.10, 0.08, 0.10]}}  # estimated: hip yaw housing above the hip
      - {joint: RLEG_JOINT1, parent: RLEG_LINK0, xyz: [0.0, 0.0, 0.0], axis: x,
         limits: [-35, 20], velocity: 220, gear: 240,
         torque: 235,                # 1.4 * 240 * 0.7 (roll carries the body in single support)
         link: RLEG_LINK1, mass: 0.806, com: [0.0, 0.0, 0.0], inertia: {box: [0.08, 0.08, 0.08]}}
      - {joint: RLEG_JOINT2, parent: RLEG_LINK1, xyz: [0.0, 0.0, 0.0], axis: y,
         limits: [-125, 42], velocity: 250, gear: 180,
         torque: 176,                # 1.4 * 180 * 0.7
         link: RLEG_LINK2, mass: 2.076, com: [0.0, 0.0, -0.11], inertia: {cylinder: [0.06, 0.30]}}  # thigh 0.300 S3; estimated CoM nearer the hip (motors)
      - {joint: RLEG_JOINT3, parent: RLEG_LINK2, xyz: [0.0, 0.0, -0.300], axis: y,    # thigh S3
         limits: [-2, 150], velocity: 230, gear: 200,
         torque: 196,                # 1.4 * 200 * 0.7
         link: RLEG_LINK3, mass: 1.748, com: [0.0, 0.0, -0.12], inertia: {cylinder: [0.055, 0.30]}}
      - {joint: RLEG_JOINT4, parent: RLEG_LINK3, xyz: [0.0, 0.0, -0.300], axis: y,    # shank S3
         limits: [-75, 42], velocity: 290, gear: 180,
         torque: 176,                # 1.4 * 180 * 0.7
         link: RLEG_LINK4, mass: 0.654, com: [0.0, 0.0, 0.0], inertia: {box: [0.08, 0.08, 0.08]}}
      - {joint: RLEG_JOINT5, parent: RLEG_LINK4, xyz: [0.0, 0.0, 0.0], axis: x,
         limits: [-20, 35], velocity: 520, gear: 100,
         torque: 98,                 # 1.4 * 100 * 0.7
         link: RLEG_LINK5, mass: 1.339, com: [0.01, 0.0, -0.06], inertia: {box: [0.20, 0.12, 0.06]}}  # S9 1.639 minus the 0.30 sole plate (bush)
  - name: chest
    joints:
      - {joint: CHEST_JOINT0, parent: BODY, xyz: [0.032, 0.0, 0.3507], axis: z,     # estimated: OpenHRP model recollection, unpublished; gives the 1.539 m height K04 with the head below
         limits: [-45, 45], velocity: 250, gear: 207.69,
         torque: 87,                 # 0.6 * 207.69 * 0.7
         link: CHEST_LINK0, mass: 0.786, com: [0.0, 0.0, 0.0], inertia: {box: [0.10, 0.10, 0.06]}}
      - {joint: CHEST_JOINT1, parent: CHEST_LINK0, xyz: [0.0, 0.0, 0.0], axis: y,
         limits: [-5, 60], velocity: 140, gear: 381.54,
         torque: 374,                # 1.4 * 381.54 * 0.7: the chest pitch holds the whole upper body
         link: CHEST_LINK1, mass: 11.52, com: [-0.045, 0.0, 0.22], inertia: {box: [0.26, 0.34, 0.36]}}  # estimated: torso box
  - name: head
    joints:
      - {joint: HEAD_JOINT0, parent: CHEST_LINK1, xyz: [-0.007, 0.0, 0.2805], axis: z,  # estimated (neck), see CHEST_JOINT0
         limits: [-45, 45], velocity: 390, gear: 100,
         torque: 42,                 # 0.6 * 100 * 0.7
         link: HEAD_LINK0, mass: 0.375, com: [0.0, 0.0, 0.0], inertia: {box: [0.06, 0.06, 0.06]}}
      - {joint: HEAD_JOINT1, parent: HEAD_LINK0, xyz: [0.0, 0.0, 0.0], axis: y,
         limits: [-30, 45], velocity: 390, gear: 100,
         torque: 42,                 # 0.6 * 100 * 0.7
         link: HEAD_LINK1, mass: 0.993, com: [0.02, 0.0, 0.09], inertia: {box: [0.18, 0.16, 0.20]}}
  - name: right_arm
    mirror: left_arm
    joints:
      - {joint: RARM_JOINT0, parent: CHEST_LINK1, xyz: [0.008, -0.250, 0.181], axis: y,  # estimated: shoulders at y -/+0.25 (JVRC-1 template +/-0.24), height from the total height K04
         limits: [-180, 60], velocity: 240, gear: 219.23,
         torque: 92,                 # 0.6 * 219.23 * 0.7
         link: RARM_LINK0, mass: 0.810, com: [0.0, 0.0, 0.0], inertia: {box: [0.08, 0.08, 0.08]}}
      - {joint: RARM_JOINT1, parent: RARM_LINK0, xyz: [0.0, 0.0, 0.0], axis: x,
         limits: [-95, 10], velocity: 140, gear: 231.25,
         torque: 97,                 # 0.6 * 231.25 * 0.7
         link: RARM_LINK1, mass: 1.034, com: [0.0, 0.0, -0.03], inertia: {box: [0.08, 0.08, 0.10]}}
      - {joint: RARM_JOINT2, parent: RARM_LINK1, xyz: [0.0, 0.0, 0.0], axis: z,
         limits: [-92, 92], velocity: 240, gear: 266.67,
         torque: 112,                # 0.6 * 266.67 * 0.7
         link: RARM_LINK2, mass: 1.599, com: [0.0, 0.0, -0.13], inertia: {cylinder: [0.05, 0.25]}}   # upper arm 0.25 S3
      - {joint: RARM_JOINT3, parent: RARM_LINK2, xyz: [0.0, 0.0, -0.250], axis: y,    # upper arm S3
         limits: [-137, 2], velocity: 130, gear: 250,
         torque: 105,                # 0.6 * 250 * 0.7
         link: RARM_LINK3, mass: 0.777, com: [0.0, 0.0, -0.08], inertia: {cylinder: [0.045, 0.16]}}
      - {joint: RARM_JOINT4, parent: RARM_LINK3, xyz: [0.0, 0.0, -0.250], axis: z,    # forearm S3
         limits: [-92, 92], velocity: 270, gear: 145.45,
         torque: 61,                 # 0.6 * 145.45 * 0.7
         link: RARM_LINK4, mass: 0.555, com: [0.0, 0.0, 0.06], inertia: {cylinder: [0.04, 0.12]}}
      - {joint: RARM_JOINT5, parent: RARM_LINK4, xyz: [0.0, 0.0, 0.0], axis: y,
         limits: [-92, 92], velocity: 180, gear: 350,
         torque: 147,                # 0.6 * 350 * 0.7
         link: RARM_LINK5, mass: 0.574, com: [0.0, 0.0, -0.03], inertia: {box: [0.07, 0.07, 0.06]}}
      - {joint: RARM_JOINT6, parent: RARM_LINK5, xyz: [0.0, 0.0, -0.060], axis: y,    # estimated: gripper hinge below the wrist (S5 grasp point 0.14 below the wrist)
         limits_rad: [-1.0, 1.0], velocity: 330, gear: 200,                            # S1 placeholder range
         torque: 84,                 # 0.6 * 200 * 0.7
         link: RARM_LINK6, mass: 0.57, com: [0.0, 0.0, -0.04], inertia: {box: [0.06, 0.04, 0.09]}}

# Named frames (URDF: massless links on fixed joints; MJCF: sites), identical in both files.
# Contact surfaces: the frame's z axis points into the robot (along the force the environment applies), so
# that in contact it coincides with the target frame whose z is the environment's outward normal.
surfaces:
  - name: r_sole                   # mirrored: l_sole
    link: RLEG_SOLE                # the sole plate (bush child)
    kind: planar
    xyz: [0.015, -0.010, -0.020]   # sole centre: ankle 15 mm behind and 10 mm inward of it (S3 AnklePosition); 0.105 below the ankle axis (S3, S4) with the bush at 0.085
    size: [0.2172, 0.138]          # S3: the 4 corner points p0 (front left), p1 (front right), p2 (back right), p3 (back left)
  - name: r_wrist                  # mirrored: l_wrist
    link: RARM_LINK5
    kind: point
    xyz: [0.0, 0.0, 0.0]           # centre of the wrist pad sphere (on the wrist axes); its target is the table top + radius
    radius: 0.04                   # estimated: wrist housing, wider than the hand capsule so the hand clears the table
  - name: seat
    link: BODY
    kind: planar
    xyz: [-0.03, 0.0, -0.115]      # estimated: underside of the waist housing, which rests on the chair
    size: [0.16, 0.18]

# The parts generic code refers to by role (the simulation's verdicts and plots, the benchmark plans), right
# leg; the left one is its mirror image.
leg:
  sole: r_sole                     # the foot's contact surface (on the floor in half-sitting)
  ankle: r_ankle                   # frame on the ankle axes
  knee: RLEG_JOINT3                # the knee, whose torque the paper plots (Fig. 6)
seat_surfaces: [seat]              # the surfaces a seated robot rests on (the simulation's `seated` verdict)

# Extra named frames (not contact surfaces).
frames:
  - {name: r_ankle, link: RLEG_LINK5, xyz: [0.0, 0.0, 0.0]}
  - {name: r_hand, link: RARM_LINK6, xyz: [0.0, 0.0, -0.0475]}   # S5: hand contact 0.1075 below the wrist
  - {name: gaze, link: HEAD_LINK1, xyz: [0.08, 0.0, 0.08]}

# Collision primitives (FCL/coal and MuJoCo): capsules between two points [m] of the link frame, radius [m].
# Named bodies are what scenarios refer to; one body may have several primitives.
collision:
  - {body: waist, link: BODY, capsule: {from: [-0.02, -0.10, 0.02], to: [-0.02, 0.10, 0.02], radius: 0.115}}
  # the seat pad under the waist housing (surface seat, 2 cm below the capsule above): its centre line, front to
  # back, bottom at the seat surface; without it the planner let the pad into the chair while its waist capsule
  # was still clear
  - {body: waist, link: BODY, capsule: {from: [-0.09, 0.0, -0.095], to: [0.01, 0.0, -0.095], radius: 0.02}, pad: seat}
  - {body: torso, link: CHEST_LINK1, capsule: {from: [-0.02, -0.09, 0.08], to: [-0.02, 0.09, 0.08], radius: 0.14}}
  - {body: torso, link: CHEST_LINK1, capsule: {from: [-0.02, -0.11, 0.24], to: [-0.02, 0.11, 0.24], radius: 0.13}}
  - {body: head, link: HEAD_LINK1, capsule: {from: [0.01, 0.0, 0.06], to: [0.01, 0.0, 0.11], radius: 0.0925}}  # top of head at 1.539 m K04
  - {body: r_thigh, link: RLEG_LINK2, capsule: {from: [0.0, 0.0, -0.07], to: [0.0, 0.0, -0.26], radius: 0.065}}
  - {body: r_shank, link: RLEG_LINK3, capsule: {from: [0.0, 0.0, -0.03], to: [0.0, 0.0, -0.25], radius: 0.06}}
  - {body: r_foot, link: RLEG_SOLE, capsule: {from: [-0.055, -0.010, 0.025], to: [0.085, -0.010, 0.025], radius: 0.045}}   # sole-plate capsule, 0 to 0.07 above the sole
  - {body: r_upper_arm, link: RARM_LINK2, capsule: {from: [0.0, 0.0, -0.05], to: [0.0, 0.0, -0.20], radius: 0.055}}
  - {body: r_forearm, link: RARM_LINK3, capsule: {from: [0.0, 0.0, -0.04], to: [0.0, 0.0, -0.205], radius: 0.045}}
  - {body: r_hand, link: RARM_LINK6, capsule: {from: [0.0, 0.0, 0.0], to: [0.0, 0.0, -0.08], radius: 0.03}}
  # the wrist pad (surface r_wrist: a sphere of radius 0.04 on the wrist axes): without it the planner let the pad
  # clip the table's edge on its way to the table top, the hand and forearm capsules being clear
  - {body: r_wrist_pad, link: RARM_LINK5, capsule: {from: [0.0, 0.0, 0.001], to: [0.0, 0.0, -0.001], radius: 0.04}, pad: r_wrist}

# Pairs never checked for self-collision: links joined by a joint chain of length <= 1 between their bodies,
# or overlapping by construction.
adjacent:
  - [waist, torso]
  - [waist, r_thigh]
  - [r_thigh, r_shank]
  - [r_shank, r_foot]
  - [torso, r_upper_arm]
  - [torso, head]
  - [r_upper_arm, r_forearm]
  - [r_forearm, r_hand]
  - [r_forearm, r_wrist_pad]
  - [r_hand, r_wrist_pad]

# Half-sitting posture [S4], degrees; unlisted joints are 0.
half_sitting:
  RLEG_JOINT2: -26
  RLEG_JOINT3: 50
  RLEG_JOINT4: -24
  RARM_JOINT0: 15
  RARM_JOINT1: -10
  RARM_JOINT3: -30
  RARM_JOINT6_rad: 0.1            # gripper about 0.1 rad [S4]
  waist_height: 0.648702          # S4, S5 [m]

# MuJoCo joint-space PD gains used for tracking (position actuators kp and joint damping kv).
# estimated: kp ~ 1e4 N.m/rad on heavy joints gives < 0.5 deg deflection under ~50 N.m; kv for ~critical damping
# of the reflected link inertias. Per chain, per joint index.
pd_gains:
  leg:   {kp: [4000, 6000, 6000, 6000, 6000, 4000], kv: [40, 60, 60, 60, 60, 40]}
  chest: {kp: [4000, 8000], kv: [40, 80]}
  head:  {kp: [300, 300], kv: [3, 3]}
  arm:   {kp: [2000, 2000, 1000, 1000, 300, 300, 100], kv: [20, 20, 10, 10, 3, 3, 1]}
