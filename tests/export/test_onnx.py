"""The graph under onnxruntime against the JAX law (both forms: reference baked, reference as inputs), its
named and documented inputs and outputs, and the ONNX law driving the MuJoCo C walker as the JAX law does."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.export import controller as C
from gait_mjx.export import onnx_export as X
from tests.export.conftest import standing_c_walker


def _random_inputs(p: X.Prepared, batch: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    reference_inputs = p.subject is None
    x = {}
    for name, shape in zip(C.input_names(reference_inputs), C.input_shapes(p.spec, p.consts[0], reference_inputs, batch)):
        x[name] = (0.3 * rng.normal(size=shape)).astype(np.float32)
    x["gait_phase"] = rng.uniform(size=(batch, 1)).astype(np.float32)
    x["policy_tick"] = (rng.uniform(size=(batch, 1)) < 0.5).astype(np.float32)
    x["foot_contact"] = (rng.uniform(size=(batch, 2)) < 0.5).astype(np.float32)
    x["pelvis_height_m"] += 0.9
    if reference_inputs:
        for k, v in p.consts[0].arrays().items():
            x[k] = np.broadcast_to(v, (batch,) + v.shape).copy()
        x["ref_ff_coeffs"] = (5.0 * rng.normal(size=x["ref_ff_coeffs"].shape)).astype(np.float32)
        x["ref_stride_time_s"] *= (1.0 + 0.1 * rng.uniform(size=(batch, 1))).astype(np.float32)
    return x


@pytest.mark.parametrize("form", ["baked", "inputs"])
def test_onnxruntime_equals_the_jax_law(prepared, form):
    p = prepared[0] if form == "baked" else prepared[1]
    sess = X.session(p.model.SerializeToString())
    for batch in (1, 64):  # the batch axis is symbolic
        x = _random_inputs(p, batch)
        names = C.input_names(p.subject is None)
        got = sess.run(None, {n: x[n] for n in names})
        want = [np.asarray(v) for v in jax.jit(p.fn)(*[jnp.asarray(x[n]) for n in names])]
        assert [g.shape for g in got] == [w.shape for w in want] == [(batch, 4), (batch, 4), (batch, 34)]
        assert np.abs(got[0] - want[0]).max() <= X.TORQUE_TOL_NM
        assert np.abs(got[1] - want[1]).max() <= X.ACTION_TOL
        assert np.abs(got[2] - want[2]).max() <= X.OBSERVATION_TOL
        hold = x["policy_tick"][:, 0] < 0.5
        np.testing.assert_array_equal(got[1][hold], np.clip(x["held_action"][hold], -1, 1))


def test_inputs_and_outputs_are_named_and_documented(prepared):
    baked, inputs = prepared
    X.annotate(baked.model, baked.io, {"subject": "s0"})
    g = baked.model.graph
    assert [i.name for i in g.input] == C.input_names(False)
    assert [o.name for o in g.output] == ["torque_nm", "action", "observation"]
    assert all(v.doc_string.startswith("[") for v in list(g.input) + list(g.output))
    assert {p.key for p in baked.model.metadata_props} == {"gait_mjx.subject"}
    assert [i.name for i in inputs.model.graph.input] == C.input_names(True)
    shapes = {r["name"]: r["shape"] for r in inputs.io["inputs"]}
    assert shapes["ref_joint_coeffs"] == ["B", 7, 13] and shapes["held_action"] == ["B", 4]


def test_onnx_law_drives_the_c_walker_as_the_jax_law_does(env, prepared):
    from gait_mjx.export.closed_loop import drive_c_walker

    p = prepared[0]
    sess = X.session(p.model.SerializeToString())
    start = standing_c_walker(env)

    class Start:  # what CWalker.set_state reads of an env state
        pipeline_state = type("D", (), {"qpos": start.data.qpos.copy(), "qvel": start.data.qvel.copy(),
                                        "xfrc_applied": start.data.xfrc_applied.copy(), "time": 0.0})
        info = {"phase": 0.0}

    a = drive_c_walker(env, 0, Start, X.onnx_law(sess, p, 0), seconds=0.2)
    b = drive_c_walker(env, 0, Start, X.jax_law(p, 0), seconds=0.2)
    assert a.law_calls == 20 * p.spec.substeps
    assert np.abs(a.signals["torque_nm"] - b.signals["torque_nm"]).max() < X.TORQUE_TOL_NM
    assert np.abs(a.signals["q"] - b.signals["q"]).max() < 1e-5
