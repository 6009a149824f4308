defaults:
  - cotransport_cluttered_config
  - _self_

# cotransport-env's cotransport_env/data/configs/cluttered.yaml as a BenchMARL task (cotransport_env.integrations.benchmarl).
scenario: cluttered
# "residual": the distributed controller flies and the policy adds a residual to each rotor's
# thrust; "thrust": the policy commands the thrusts alone.
action_mode: residual
# Episode length in control steps; null keeps the scenario's own (sim.max_steps).
max_steps: null
# Further config overrides by dotted path, as for parallel_env (for example env.tube_radius: 0.5).
overrides: {}
