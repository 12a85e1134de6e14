"""Pack a training run's weights for shipping: `python -m tvenet_jax.training.pack_weights --checkpoint RUN --out
weights/NAME` writes weights.npz (float16), config.json and meta.json (training/weights.py)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tvenet_jax.training import config as C
from tvenet_jax.training.checkpoint import load_variables
from tvenet_jax.training.weights import WEIGHTS_FILE, code_revision, save_weights


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tvenet_jax.training.pack_weights", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, type=Path, help="train.run workdir or its checkpoints folder")
    p.add_argument("--out", required=True, type=Path, help="output folder, e.g. weights/<name>")
    p.add_argument("--step", type=int, help="checkpoint step (default: the latest)")
    args = p.parse_args(argv)
    try:
        cfg, variables = load_variables(args.checkpoint, args.step)
    except C.ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    metrics = args.checkpoint / "metrics.jsonl"
    frames = None
    if metrics.is_file():
        rows = [json.loads(r) for r in metrics.read_text().splitlines() if r.strip().startswith("{")]
        frames = max((r.get("step", 0) for r in rows), default=None)
    out = save_weights(variables, cfg, args.out, {"source": str(args.checkpoint), "revision": code_revision(),
                                                  "env_frames": frames})
    size = (out / WEIGHTS_FILE).stat().st_size
    print(f"wrote {out / WEIGHTS_FILE} ({size / 1e6:.1f} MB), config.json, meta.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
