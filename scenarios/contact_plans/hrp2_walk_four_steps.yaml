# HRP-2 walking four steps forward (right, left, right, left; 0.1 m steps, feet together at the end), in the
# momentumopt contact-plan format (machines-in-motion/kino_dynamic_opt):
#   effcnt_<name>: [[t_ini, t_end, px, py, pz, qw, qx, qy, qz, type, terrain_id], ...]
# Positions are the sole centres [m] (half-sitting: x = 0.0245, y = -/+0.105), z = 0 on the floor; type 1 = flat.
contact_plan:
  effcnt_rf: [[0.0, 1.0,   0.0245, -0.105, 0.0,   1.0, 0.0, 0.0, 0.0,   1, -1],
              [1.8, 4.2,   0.1245, -0.105, 0.0,   1.0, 0.0, 0.0, 0.0,   1, -1],
              [5.0, 7.4,   0.3245, -0.105, 0.0,   1.0, 0.0, 0.0, 0.0,   1, -1]]
  effcnt_lf: [[0.0, 2.6,   0.0245,  0.105, 0.0,   1.0, 0.0, 0.0, 0.0,   1, -1],
              [3.4, 5.8,   0.2245,  0.105, 0.0,   1.0, 0.0, 0.0, 0.0,   1, -1],
              [6.6, 7.4,   0.3245,  0.105, 0.0,   1.0, 0.0, 0.0, 0.0,   1, -1]]
