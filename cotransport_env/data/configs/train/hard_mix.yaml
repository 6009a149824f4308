# A training distribution built on `hard` (motor lag, mass/inertia/CoM errors, wind and gusts,
# plus paper_robust's noise, 5 cm attachment perturbation and 0.1 m initial error): other team
# sizes, radii, masses and references, beside (not on) the values the suites test where they
# can be; the thin-margin N = 6 team flies paper_robust (hard's wind would saturate it).
# Format: train/runs/scenario_mix.py.  Like residual_mix.yaml, training on it made the validation error
# worse than the integral base alone in the runs of cotransport_env/data/models/README.md (open problem).
name: hard_mix
copies:
  - {base: hard, copies: 2}
  - {base: hard, overrides: {attachments.num_quadrotors: 10}}
  - {base: hard, overrides: {attachments.num_quadrotors: 14}}
  - {base: hard, overrides: {attachments.radius: 0.4}}
  - {base: hard, overrides: {attachments.radius: 0.7}}
  - {base: hard, overrides: {payload.mass: 1.7, payload.inertia: [0.1445, 0.1445, 0.289]}}
  - {base: hard, overrides: {payload.mass: 2.2, payload.inertia: [0.187, 0.187, 0.374]}}
  - {base: hard, overrides: {reference.name: random, reference.scale: 1.0,
                             reference.height: 0.2, reference.period: 10.0,
                             reference.seed: 7001}}
  - {base: paper_robust, overrides: {attachments.num_quadrotors: 6}}
validation:                      # besides --config (hard)
  - {base: paper_robust}
