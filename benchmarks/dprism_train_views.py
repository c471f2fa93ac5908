"""A finished D-Prism run against its own training views: the mean PSNR of its renders over every
training frame (at the training resolution and crop), and a PNG of chosen frames, the training
image left and the render right. It reads only what the method trains on (no GT geometry).

    python benchmarks/dprism_train_views.py --data data/rubiks_cube --run runs/dprism/rubiks_cube \\
        --options '{"loss": {"parsi": 0.0}}' --times 0,0.15,0.3,0.5 --out cube.png

--options must be the run's own D-Prism options (the checkpoint is refused otherwise).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True, help="a sequence folder")
    p.add_argument("--run", type=Path, required=True, help="the run's work folder (checkpoint.pt)")
    p.add_argument("--options", default="{}", help="the run's D-Prism options, JSON")
    p.add_argument("--times", default="0,0.25,0.5,0.75", help="comma-separated times of the frames in the PNG")
    p.add_argument("--out", type=Path, help="PNG to write")
    p.add_argument("--zoom", type=int, default=3, help="pixel repeat in the PNG")
    args = p.parse_args()

    from dynprim_bench.metrics.image import psnr as image_psnr
    from dynprim_bench.sequence import load_sequence
    from method.adapter import DPrismMethod

    if not (args.run / "checkpoint.pt").is_file():
        raise SystemExit(f"{args.run}: no checkpoint.pt")
    seq = load_sequence(args.data)
    trainer = DPrismMethod(progress=False, **json.loads(args.options)).make_trainer(seq, args.run)
    trainer.try_resume()
    model, data = trainer.model.eval(), trainer.data
    renders = []
    with torch.no_grad():
        for i, t in enumerate(data.times):
            out = model.render(data.cameras[i], float(t), trainer.bg, backend=trainer.backend, with_mask=False)
            renders.append(out["rgb"].clamp(0, 1).numpy())
    psnr = np.array([image_psnr(r, data.images[i].numpy()) for i, r in enumerate(renders)])
    print(f"{args.run}: iteration {trainer.iteration}, {model.prims.n_primitives} primitives, "
          f"opacity {model.prims.opacity.min():.2f}-{model.prims.opacity.max():.2f}, "
          f"training-view PSNR {psnr.mean():.2f} dB (min {psnr.min():.2f}) over {len(psnr)} frames")
    tenth = np.minimum((data.times * 10).astype(int), 9)
    print("PSNR by tenth of the sequence: " + " ".join(f"{psnr[tenth == b].mean():.1f}" for b in range(10) if (tenth == b).any()))
    if args.out is not None:
        rows = []
        for t in (float(x) for x in args.times.split(",")):
            i = int(np.argmin(np.abs(data.times - t)))
            rows.append(np.concatenate([data.images[i].numpy(), renders[i]], 1))
        image = np.kron(np.concatenate(rows, 0), np.ones((args.zoom, args.zoom, 1)))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(args.out, np.round(image * 255).astype(np.uint8))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
