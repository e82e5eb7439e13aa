"""``robustloc-stream`` (``python -m robustloc.inference``): localise a folder of images or a video
frame by frame with a trained checkpoint, and write the trajectory as a TUM file.

::

    robustloc-stream --checkpoint runs/x/checkpoints/last.ckpt --input frames/ --out est.tum
    robustloc-stream --checkpoint model.ckpt --config run/.hydra/config.yaml --input drive.mp4 \\
        --out est.tum --window centred
    robustloc-stream --checkpoint best.ckpt --input data/synth_loop/test_a/images \\
        --out est.tum --rerun est.rrd        # then: rerun est.rrd

The network, its weights, translation statistics and window (``n_frames``, ``skip``, image
and crop size) come from the checkpoint alone (:mod:`robustloc.inference.checkpoint`); the
command line's ``--n-frames`` ... ``--crop-size`` win over the recorded window, and ``--config``
(a run's config, or a YAML file of ``RobustLoc`` arguments) over the recorded network.
"""

from __future__ import annotations

import argparse
import sys

from robustloc.options import add_checkpoint_arguments, add_deprecated, positive_int

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="robustloc-stream",
        description="Localise a folder of images or a video frame by frame; write a TUM file.")
    add_checkpoint_arguments(p)
    p.add_argument("--input", required=True,
                   help="a folder of images (ordered by integer name or natural order) or a video")
    p.add_argument("--out", help="TUM trajectory file to write (required)")
    add_deprecated(p, "--output", "--out", "out")
    # robustloc.inference.streaming.WINDOWS, written out: --help and its errors need no torch.
    p.add_argument("--window", choices=("causal", "centred"), default="causal",
                   help="causal: past frames only, no delay; centred: training's windows, "
                        "delayed by (n_frames // 2) * skip frames (default: causal)")
    p.add_argument("--n-frames", type=positive_int,
                   help="frames per window (default: the checkpoint's)")
    p.add_argument("--skip", type=positive_int,
                   help="frames between window frames (default: the checkpoint's)")
    p.add_argument("--image-size", type=positive_int,
                   help="shorter side after resizing (default: the checkpoint's)")
    p.add_argument("--crop-size", type=positive_int, help="centre crop (default: the checkpoint's)")
    p.add_argument("--live", action="store_true", help="print each pose (TUM line) when emitted")
    p.add_argument("--rerun", metavar="OUT.rrd",
                   help="also write a rerun recording: each frame, the estimated and (for a "
                   "prepared sequence's images/ folder) true trajectory, the per-frame error "
                   "(needs pip install 'robustloc[viz]')")
    p.add_argument("--timestamp-seconds", type=float, default=None, metavar="S",
                   help="seconds per unit of the image file names' numbers (1e-6 for "
                   "microseconds); default: the prepared sequence's meta.json, 1 for a video, "
                   "else the numbers as they are")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``robustloc-stream``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.out is None:
        parser.error("the following arguments are required: --out")
    # Imported after parsing: --help and argument errors answer without loading torch.
    import numpy as np
    import torch

    from robustloc.data.transforms import FrameTransform
    from robustloc.inference.checkpoint import load_checkpoint
    from robustloc.inference.recording import StreamRecording
    from robustloc.inference.sequence import NonFiniteOutputError
    from robustloc.inference.sources import iter_frames, timestamp_seconds
    from robustloc.inference.streaming import StreamingLocalizer
    from robustloc.trajectory import format_tum, write_tum

    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    try:
        loaded = load_checkpoint(args.checkpoint, args.config, device)
        window = loaded.window(n_frames=args.n_frames, skip=args.skip,
                               image_size=args.image_size, crop_size=args.crop_size)
        n_frames, skip = window["n_frames"], window["skip"]
        image_size, crop_size = window["image_size"], window["crop_size"]
        minimum = getattr(loaded.model, "min_image_size", 1)
        if (crop_size or image_size) < minimum:
            raise ValueError(f"--image-size {crop_size or image_size}: this network needs at "
                             f"least {minimum} px (its grid or self-cross graph needs a 2 x 2 map)")
        transform = FrameTransform(image_size, crop_size)
        localizer = StreamingLocalizer(loaded.model, loaded.stats, n_frames, skip, args.window,
                                       transform)
        seconds = (args.timestamp_seconds if args.timestamp_seconds is not None
                   else timestamp_seconds(args.input))
        recording = StreamRecording(args.rerun, args.input, seconds) if args.rerun else None
        frames = iter_frames(args.input)
        timestamps, ts, qs = [], [], []
        for pose in localizer.run(recording.frames(frames) if recording else frames):
            timestamps.append(pose.timestamp)
            ts.append(pose.t)
            qs.append(pose.q)
            if recording:
                recording.pose(pose)
            if args.live:
                print(format_tum([pose.timestamp], pose.t[None], pose.q[None], seconds), end="",
                      flush=True)
        write_tum(args.out, np.asarray(timestamps), np.stack(ts), np.stack(qs), seconds)
        if recording:
            recording.close()
    except NonFiniteOutputError as err:
        print(f"robustloc-stream: {args.checkpoint}: {err}; no results written", file=sys.stderr)
        return 1
    except (OSError, ValueError) as err:
        print(f"robustloc-stream: {err}", file=sys.stderr)
        return 1
    print(f"robustloc-stream: {len(timestamps)} poses ({args.window} windows of {n_frames} "
          f"frames, skip {skip}) -> {args.out}", file=sys.stderr)
    return 0
