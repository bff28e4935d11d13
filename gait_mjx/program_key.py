"""A key that names a jitted program without tracing it: its builder's static inputs and its arguments' types.

Lowering a large program (the training epoch, the quality probe, the MJX check) traces it in Python, seconds
each. ``gait_mjx.training.precompile`` compiles a run's programs ahead of time from a placeholder of the
run; the run can then take them over without lowering its own copy when both were built by the same
builder (``make_trainer``, ``make_quality_probe``, ``check_on_mjx``) from the same static inputs (the
config, the subjects, the mass scales, the check's slots) and are called with arguments of the same
structure, shapes and dtypes: that is what jit's own cache compares, with the builder's inputs in place
of the function's identity. The builders name their static inputs; :func:`program_key` adds the rest.
``tests/training/test_precompile.py`` holds that equal keys lower to equal programs.
"""

from __future__ import annotations

from typing import Any, Hashable

import numpy as np


def program_key(static: Hashable, *args: Any) -> tuple:
    """``(static, tree structure of args, ((shape, dtype, weak_type) of every leaf))``: hashable, comparable.

    ``args``: arrays, ``jax.ShapeDtypeStruct``s or pytrees of them (the program's arguments)."""
    import jax

    leaves, treedef = jax.tree.flatten(args)
    avals = tuple((tuple(np.shape(x)), str(np.dtype(x.dtype)), bool(getattr(x, "weak_type", False))) for x in leaves)
    return (static, treedef, avals)
