"""Table 4's exchange study: one run's mapper (with its pose estimator) and another run's policies, as one
weights folder.

    python -m train.exchange --mapper runs/abl_tmf_aux --policies runs/abl_resnet18 --out runs/x_tfpm_respol
    python -m train.evaluate --agent tvenet --checkpoint runs/x_tfpm_respol ...

The mapper side brings `mapper`, `pose` and `pose_gate` (the pose estimator reads the mapper's maps) and its
config (the mapper kind decides `--agent tvenet` or `occant`); the policy side brings `global_policy` and
`local_policy`. Both runs must agree on what the policies consume: the policy networks' configs and the maps
(`nets.global_policy`, `nets.local_policy`, `maps`); a difference is an error naming the keys.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from tvenet_jax.agents.registry import LEARNED
from tvenet_jax.training import config as C
from tvenet_jax.training.checkpoint import load_variables
from tvenet_jax.training.weights import code_revision, flatten, save_weights

MAPPER_SIDE = ("mapper", "pose", "pose_gate")
POLICY_SIDE = ("global_policy", "local_policy")


def shared_differences(a: C.TrainConfig, b: C.TrainConfig) -> list[str]:
    """Keys of what the policies consume (policy network configs, maps) that differ between `a` and `b`."""
    def view(cfg):
        d = C.to_dict(cfg)
        nets = d["nets"]
        return flatten({"nets.global_policy": nets["global_policy"], "nets.local_policy": nets["local_policy"],
                        "maps": d["maps"]}, sep=".")

    va, vb = view(a), view(b)
    return [f"{k}: {va.get(k)!r} (mapper run) vs {vb.get(k)!r} (policy run)"
            for k in sorted(set(va) | set(vb)) if va.get(k) != vb.get(k)]


def exchange(mapper_run: str | Path, policy_run: str | Path):
    """(config, variables) of `mapper_run`'s mapper side with `policy_run`'s policies. Raises ConfigError."""
    cfg_m, var_m = load_variables(mapper_run)
    cfg_p, var_p = load_variables(policy_run)
    diff = shared_differences(cfg_m, cfg_p)
    if diff:
        raise C.ConfigError(f"--mapper {mapper_run} and --policies {policy_run}: their policies see different "
                            f"inputs ({'; '.join(diff[:4])}); exchange runs trained with the same policy and map "
                            "settings")
    variables = {k: var_m[k] for k in MAPPER_SIDE} | {k: var_p[k] for k in POLICY_SIDE}
    cfg = dataclasses.replace(cfg_m, nets=dataclasses.replace(
        cfg_m.nets, global_policy=cfg_p.nets.global_policy, local_policy=cfg_p.nets.local_policy))
    return cfg, variables


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.exchange", description=__doc__.splitlines()[0])
    p.add_argument("--mapper", required=True, type=Path, help="run or weights folder giving mapper + pose estimator")
    p.add_argument("--policies", required=True, type=Path, help="run or weights folder giving both policies")
    p.add_argument("--out", required=True, type=Path, help="output weights folder (float32: the runs' exact values)")
    args = p.parse_args(argv)
    try:
        cfg, variables = exchange(args.mapper, args.policies)
    except C.ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    save_weights(variables, cfg, args.out, {"exchange": {"mapper": str(args.mapper), "policies": str(args.policies)},
                                            "revision": code_revision()}, dtype=np.float32)
    agent = next(name for name, kind in LEARNED.items() if kind == cfg.nets.mapper.kind)
    print(f"wrote {args.out} ({cfg.nets.mapper.kind} mapper of {args.mapper}, policies of {args.policies}); "
          f"evaluate with --agent {agent}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
