"""Evaluation of a trained run: deterministic rollouts of the policy and of plain PD on the MJX walker,
gait-cycle metrics, the comparison with the method's numbers, robustness to link-mass error,
generalisation to held-out subjects, figures, a video and the report (``gait-mjx eval``/``sweep``).

Modules: ``metrics`` (NumPy), ``rollouts`` (JAX/MJX), ``evaluate`` (orchestration), ``plots``,
``video``, ``report`` (with ``report_starts``, ``report_format``), ``sweep``, ``cli``. See docs/evaluation.md.
"""
