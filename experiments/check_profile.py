"""Where the MJX check's seconds go on this device (``feedforward.check_on_mjx``'s pieces, timed apart).

    python experiments/check_profile.py [SECONDS]     (default 10; 20 s is timed after it)

The gpu config's placeholder env (no ILC), its start states, then per check length: the slots' systems
(``WalkerEnv.slot_sys``), their start states stacked on the host (``stack_states``) and, for comparison, with
``jnp.stack`` per leaf (what ``check_on_mjx`` did before: a program per leaf shape on its first use), lowering
(``lower_check_keyed``), XLA compile, and three runs of ``check_on_mjx`` with that executable. The committed
H200 numbers were taken with an earlier form of this script that timed ``_check_inputs``, the key and the
executable alone (their names in that JSON). Writes ``$OUT/check_profile.json``
(default /tmp). Measured on one H200: experiments/results/setup_compare_nvidia_h200/check_probe.json.
"""
import json
import os
import sys
import time

T0 = time.monotonic()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from gait_mjx.configs import gpu  # noqa: E402
from gait_mjx.data.reference import default_reference_path, load_references  # noqa: E402
from gait_mjx.envs import feedforward as ff  # noqa: E402
from gait_mjx.training.precompile import placeholder_env  # noqa: E402

TRANSIENT_S = 3.0


def main(first_seconds: float) -> dict:
    out = {"device": str(jax.devices()[0].device_kind), "import_s": round(time.monotonic() - T0, 3)}

    def tick(name, t):
        out[name] = round(time.monotonic() - t, 3)
        print(name, out[name], flush=True)

    cfg = gpu.config()
    subjects = load_references(default_reference_path())
    t = time.monotonic()
    env = placeholder_env(cfg, subjects)
    tick("env_s", t)
    twin = env.feedforward_twin()
    nominal = [env.nominal_combination(i) for i in range(len(subjects))]
    t = time.monotonic()
    starts = env.feedforward_start_states(nominal, twin)
    tick("start_states_s", t)
    t = time.monotonic()
    env.feedforward_start_states(nominal, twin)
    tick("start_states_again_s", t)
    combos = env.feedforward_check_combinations(range(len(subjects)))
    slot_starts = [starts[nominal.index(c)] for c in combos]
    out["slots"] = len(combos)
    coeffs = np.zeros((len(combos), env.action_size, 2 * cfg.env.control.feedforward_harmonics + 1))
    for seconds in (first_seconds, 20.0):
        p = f"check{int(seconds)}_"
        t = time.monotonic()
        jax.block_until_ready(env.slot_sys(combos)[0])
        tick(p + "slot_sys_s", t)
        t = time.monotonic()
        jax.block_until_ready(ff.stack_states(slot_starts))
        tick(p + "stack_states_s", t)
        t = time.monotonic()
        jax.block_until_ready(jax.tree.map(lambda *x: jnp.stack(x), *slot_starts))
        tick(p + "jnp_stack_s", t)
        t = time.monotonic()
        lowered, key = ff.lower_check_keyed(env, combos, None, seconds, TRANSIENT_S, starts=slot_starts, coeffs=coeffs)
        tick(p + "lower_s", t)
        t = time.monotonic()
        exe = lowered.compile()
        tick(p + "compile_s", t)
        for r in range(3):
            t = time.monotonic()
            res = ff.check_on_mjx(env, combos, slot_starts, coeffs, seconds, TRANSIENT_S, compiler=lambda name, low, k=None: exe)
            tick(p + f"check_on_mjx_run{r}_s", t)
        out[p + "rmse0"] = [float(x) for x in res[0]]
    return out


if __name__ == "__main__":
    result = main(float(sys.argv[1]) if len(sys.argv) > 1 else 10.0)
    dest = os.path.join(os.environ.get("OUT", "/tmp"), "check_profile.json")
    with open(dest, "w") as f:
        json.dump(result, f, indent=1)
    print(json.dumps(result))
