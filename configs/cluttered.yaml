# The paper's Fig. 10 setting in spirit: 8 quadrotors carry the payload through a corridor and
# under a wall along a waypoint course whose segment times come from Algorithm 1 (our waypoints:
# the paper's FMT* path is not published; see cotransport_env/trajectory/references.py).
base: paper_8quad
reference:
  name: cluttered                # min-snap through CLUTTERED_WAYPOINTS, Algorithm 1 times (28.8 s)
sim:
  max_steps: 3200                # 32 s: the course and 3 s of hover at its end
