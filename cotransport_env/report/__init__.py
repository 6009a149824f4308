"""The paper's report: its figures and tables, the command that writes them, and the 3D scene.

``reproduce`` (``python -m cotransport_env.report.reproduce``) and ``reproduce_run`` (its work),
``figures``, ``tables``, and ``view`` (the viewer's scene).  Nothing is imported here.
"""
