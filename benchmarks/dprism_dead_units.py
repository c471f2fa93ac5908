"""Live units per hidden layer of a trained D-Prism deformation network, and how far its primitives move.

    python benchmarks/dprism_dead_units.py runs/dprism/sunglasses [runs/dprism/door ...]
    python benchmarks/dprism_dead_units.py --trace data/rubiks_cube --until 650 --every 50 [--options JSON]

The second form trains the cpu preset (with --options, nested overrides as in dprism_sweep.py) and
prints the live units and the spread of the network's offsets over t every --every iterations,
which shows when a layer dies.

A unit is live when it is positive for at least one (primitive, time) input over 50 times in [0, 1].
A layer with no live unit makes the offsets one constant (bias only) and stops every gradient to
the layers before it: the primitives then never move ("max T displacement" 0).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from method.config import ModelConfig
from method.deformation import DeformNetwork, live_unit_masks


def live_units(net: DeformNetwork, T: torch.Tensor, times: torch.Tensor) -> list[int]:
    return [int(m.sum()) for m in live_unit_masks(net, T, times)]


def trace(sequence: Path, until: int, every: int, options: dict) -> None:
    import tempfile

    from dynprim_bench.sequence import load_sequence
    from dynprim_bench.threads import configure_threads
    from method.adapter import DPrismMethod

    configure_threads()
    seq = load_sequence(sequence)
    times = torch.linspace(0, 1, 50)
    with tempfile.TemporaryDirectory() as work:
        trainer = DPrismMethod(progress=False, seed=0, **options).make_trainer(seq, Path(work))
        while trainer.iteration < min(until, trainer.total):
            trainer.step()
            if trainer.iteration % every == 0:
                net, T = trainer.model.deform, trainer.model.prims.T.detach()
                with torch.no_grad():
                    dT = torch.stack([net(T, t)[0] for t in times])
                print(f"iteration {trainer.iteration} ({trainer.stage()}): live units per layer {live_units(net, T, times)}; "
                      f"largest change of dT over t {float((dT - dT[0]).norm(dim=-1).max()):.4f}", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="*", type=Path, help="D-Prism run folders (checkpoint.pt)")
    p.add_argument("--trace", type=Path, help="a sequence folder to train on while tracing")
    p.add_argument("--until", type=int, default=650)
    p.add_argument("--every", type=int, default=50)
    p.add_argument("--options", default="{}", help="D-Prism overrides as JSON")
    args = p.parse_args()
    if args.trace:
        trace(args.trace, args.until, args.every, json.loads(args.options))
    for run in args.runs:
        if not (run / "checkpoint.pt").is_file():
            raise SystemExit(f"{run}: no checkpoint.pt (a D-Prism run folder holds one)")
        ckpt = torch.load(run / "checkpoint.pt", weights_only=False, map_location="cpu")
        model_cfg = ModelConfig(**ckpt["config"]["model"])
        net = DeformNetwork(model_cfg.net_depth, model_cfg.net_width, model_cfg.k_pos, model_cfg.k_time)
        net.load_state_dict({k[len("deform."):]: v for k, v in ckpt["model"].items() if k.startswith("deform.")})
        T = ckpt["model"]["prims.T"]
        live = live_units(net, T, torch.linspace(0, 1, 50))
        moved = "n/a"
        if (run / "primitives.json").is_file():
            frames = json.loads((run / "primitives.json").read_text())["frames"]
            Ts = torch.tensor([f["T"] for f in frames])
            moved = f"{float((Ts - Ts[0]).norm(dim=-1).max()):.3f}"
        print(f"{run}: live units per layer {live} of {model_cfg.net_width}; max T displacement {moved}")


if __name__ == "__main__":
    main()
