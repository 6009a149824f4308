"""What each robot computes: the SE(3) wrench (``se3``, eqs. 7-10, its rows ``se3_rows``), the
per-robot wrench allocation (``allocation``, eqs. 11-25, and its QP cross-check
``allocation_qp``), the paper's distributed controller built from both (``distributed``), the
action units shared with the environments (``actions``) and the policy protocol (``policy``)."""
