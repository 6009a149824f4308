"""What ``train/evaluate.py`` and ``train/outside.py`` run: ``options`` and ``outside_options``
(standard library only), ``suite`` (the suite files), ``scoring`` (flying and scoring them),
``flights`` (its worker processes), ``report`` (tables, CSVs, plots), ``run`` and
``outside_run`` (the work behind each command)."""
