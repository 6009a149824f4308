# The reproduction's Fig. 10 course: 8 quadrotors carry the payload over a wall standing on the
# floor, under a wall hanging from the ceiling and around a floor-to-ceiling pillar (our
# numbers, worlds.maneuvers_world; the paper's case study is unpublished and "numerous 3D
# maneuvers" is all it says).  The reference was planned around these boxes by planning.plan
# (FMT*, then Algorithm 1 with 0.3 m clearance of the 0.7 m assembly disc, the settings of
# 'cluttered') and is stored as the course 'maneuvers' (cotransport_env/trajectory/references.py;
# planning.maneuvers_course() plans it again).  Touching a box ends the episode with reason
# "collision"; the robots do not observe the boxes.
base: paper_8quad
reference:
  name: maneuvers                # stored planned course, 25.39 s
sim:
  max_steps: 2840                # 28.4 s: the course and 3 s of hover at its end
obstacles:                       # m, inertial frame, z down (min z is a box's top)
  - {min: [3.0, -3.5, -2.0], max: [3.3, 3.5, 0.0]}     # wall to pass over (altitude <= 2 m)
  - {min: [7.0, -3.5, -4.5], max: [7.3, 3.5, -1.6]}    # wall to pass under (altitude >= 1.6 m)
  - {min: [10.5, -1.0, -4.5], max: [11.5, 1.0, 0.0]}   # pillar to go around (|y| <= 1 m)
