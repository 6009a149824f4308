# the shipped observer_tuned.yaml with both torque clamps at 2 N m (models/README's held-out lead)
observer: {cutoff_hz: 2.0, leak: 1.0, force_limit: 2.0, torque_limit: 2.0, yaw_limit: 0.05, integral_seen: false}
integral: {kip: 1.0, kiR: 14.0, force_limit: 1.0, torque_limit: 2.0}
