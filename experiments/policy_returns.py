"""Return of one 10 s episode per training walker: a trained actor (with and without exploration noise)
against plain PD, per subject x mass scale. Shows which walkers keep a run's stopping statistic down.

    .venv/bin/python experiments/policy_returns.py RUN_DIR [--sigmas 0,0.2] [--out FILE]

The walkers are those the run trained on (its config's subjects x ``run.mass_scales``, one each), reset as
in training (random phase), stepped ``env.episode_length_s`` with no auto-reset; a walker that falls stops
collecting reward. ``pd`` is the zero residual (the PD alone); a number is the actor plus Gaussian noise of
that standard deviation (the exploration of the gpu config is 0.2). Prints and writes JSON (default
RUN_DIR/policy_returns.json) with per-walker returns and each reward term's mean per episode.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))


def episode_returns(run_dir: pathlib.Path, sigmas: list[str], seed: int = 1) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from gait_mjx.agents.ddpg.train import BatchedEnv
    from gait_mjx.training.run import load_trained_policy, make_env

    pol = load_trained_policy(run_dir)
    if pol.per_subject:
        raise ValueError(f"{run_dir}: a --per-subject run; this script reads shared-policy runs")
    cfg = pol.config
    env = make_env(cfg, pol.subjects)
    n = len(env.combinations)
    steps = int(round(cfg.env.episode_length_s / env.dt))
    benv = BatchedEnv(env, n, steps, randomization_fn=env.randomization_fn(n))

    @jax.jit
    def rollout(key, actor_gain, sigma):
        s0 = benv.reset(benv.sys_v, key)

        def f(c, k):
            s, alive, ret = c
            a = actor_gain * pol.act(s.obs)
            a = jnp.clip(a + sigma * jax.random.normal(k, a.shape), -1.0, 1.0)
            ns = benv.step(benv.sys_v, s, a)
            m = {t: v * alive for t, v in ns.metrics.items()}
            return (ns, alive * (1.0 - ns.done), ret + ns.reward * alive), m

        init = (s0, jnp.ones(n), jnp.zeros(n))
        (_, _, ret), m = jax.lax.scan(f, init, jax.random.split(key, steps))
        return ret, {t: jnp.sum(v, 0) for t, v in m.items()}

    slots = env.combination_of_slot(n)
    walkers = [{"subject": env.subjects[env.combinations[c][0]].subject_id, "mass_scale": env.combinations[c][1]}
               for c in slots]
    out = {"run_dir": str(run_dir), "walkers": walkers, "episode_s": cfg.env.episode_length_s, "controllers": {}}
    for s in sigmas:
        gain, sigma = (0.0, 0.0) if s == "pd" else (1.0, float(s))
        ret, terms = rollout(jax.random.PRNGKey(seed), gain, sigma)
        ret = np.asarray(ret)
        name = "pd" if s == "pd" else f"actor_sigma_{sigma:g}"
        out["controllers"][name] = {
            "returns": [round(float(r), 1) for r in ret], "mean": float(ret.mean()),
            "terms_mean": {t.split("/")[-1]: float(np.mean(v)) for t, v in terms.items()},
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir")
    ap.add_argument("--sigmas", default="pd,0,0.2", help="comma-separated: pd and/or noise standard deviations")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    run_dir = pathlib.Path(args.run_dir)
    res = episode_returns(run_dir, [s.strip() for s in args.sigmas.split(",") if s.strip()])
    for name, c in res["controllers"].items():
        print(f"{name}: mean {c['mean']:.1f}")
        for w, r in zip(res["walkers"], c["returns"]):
            print(f"  {w['subject']} x{w['mass_scale']:.2f}: {r:8.1f}")
    out = pathlib.Path(args.out) if args.out else run_dir / "policy_returns.json"
    out.write_text(json.dumps(res, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
