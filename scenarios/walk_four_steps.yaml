# HRP-2 walks four 0.1 m steps forward on flat ground; the contact sequence comes from a momentumopt contact
# plan (scenarios/contact_plans/hrp2_walk_four_steps.yaml): see pipeline/scenario/momentumopt.py for the mapping.
name: walk_four_steps
description: >-
  HRP-2 walks four steps forward (right, left, right, left), contact plan in the momentumopt format.
robot: hrp2

environment:
  floor:
    shape: box
    size: [4.0, 4.0, 0.1]
    pose: {xyz: [0.0, 0.0, -0.05], rpy: [0.0, 0.0, 0.0]}   # top face at z = 0
    friction: 0.7

contact_plan:                       # instead of `contacts` and `phases`
  file: contact_plans/hrp2_walk_four_steps.yaml   # relative to this file
  format: momentumopt
  effectors: {effcnt_rf: r_sole, effcnt_lf: l_sole}   # momentumopt effector -> robot contact surface
  env: floor                        # environment body all contacts touch

initial_posture: half_sitting

collision:
  margin: 0.01
  pairs:
    robot_environment:
      - [r_foot, floor]
      - [l_foot, floor]
    self:
      - [r_foot, l_foot]
      - [r_shank, l_shank]
      - [r_foot, l_shank]
      - [l_foot, r_shank]

sip:
  intervals_per_phase: 4

constant_joints: [HEAD_JOINT0, HEAD_JOINT1, RARM_JOINT6, LARM_JOINT6]
