# The paper's robustness study (Sec. VI, Fig. 9 and 11): the nominal scenario plus its three
# challenges. Everything not listed here is as in paper_8quad.yaml (base).
base: paper_8quad
attachments:
  perturbation_radius: 0.05      # m, each point moved uniformly within a 5 cm disc (Sec. VI);
                                 # every robot knows its own perturbed point (authors' code)
noise:                           # independent Gaussian noise per robot, authors' code
  position: 0.02                 # m
  velocity: 0.01                 # m/s
  euler: 0.003                   # rad, on each ZYX Euler angle
  body_rate: 0.001               # rad/s
initial:
  position_error: 0.1            # m, Sec. VI ("up to 0.1 m"); the default mode "sphere" puts
                                 # every start exactly 0.1 m off, the paper's worst case, which
                                 # the committed evaluations use; position_error_mode: ball reads
                                 # "up to" literally (uniform in the ball)
