"""``robustloc-pretrain``: a ResNet trunk pretrained on procedural towns, the stand-in for
ImageNet on machines that have no ImageNet weights.

The task is per-pixel semantic segmentation (sky, road, building, vehicle, tree/pole, ground)
of the frames of a corpus of towns that no built-in scene uses
(:mod:`robustloc.data.synthetic.corpus`); it involves no camera pose, so the pose tables that
fine-tune this trunk learn their poses only from their own training traversals. The result is
``<out>/synthetic-<backbone>.pth``, a torchvision ResNet state dict that ``model.weights=synthetic``
loads (``$ROBUSTLOC_PRETRAINED_DIR``, default ``data/pretrained``), and beside it
``synthetic-<backbone>.json``: the recipe, its content hash, the held-out town's mean IoU and
pixel accuracy (and those of the per-pixel majority class, a score that needs no image), the
training time, threads and CPU.

Deterministic: a step's batch and augmentation are a function of the seed and the step number
alone, so the same recipe gives the same weights bit for bit at one thread count, and a run
killed at any point resumes from its last state file (every ``--save-every`` steps) to the same
weights. A finished trunk with the same recipe hash is not trained again; one with another
recipe is kept unless ``--overwrite``.

The recipes: ResNet18 on 64 px frames (the ``cpu`` evidence scale), ResNet34 on 128 px frames
(paper-shaped runs); ``--image-size`` and the step counts override them.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

__all__ = ["PretrainLockedError", "PretrainSpec", "main", "pretrain"]

#: Image size per backbone: the size the scale that uses it trains at.
RECIPE_IMAGE_SIZE = {"resnet18": 64, "resnet34": 128, "resnet50": 128}
STATE_VERSION = 1


@dataclass(frozen=True)
class PretrainSpec:
    """Everything that determines the pretrained weights."""

    backbone: str = "resnet18"
    towns: int = 8
    frames: int = 240
    image_size: int = 64
    held_out: int = 1
    corpus_seed: int = 0
    steps: int = 2000
    batch_size: int = 32
    lr: float = 2e-3
    weight_decay: float = 1e-4
    seed: int = 0

    def corpus(self):
        from robustloc.data.synthetic.corpus import CorpusSpec

        return CorpusSpec(self.towns, self.frames, self.image_size, seed=self.corpus_seed,
                          held_out=self.held_out)

    def digest(self) -> str:
        text = json.dumps({**asdict(self), "corpus": self.corpus().digest(),
                           "version": STATE_VERSION}, sort_keys=True)
        return hashlib.sha1(text.encode()).hexdigest()[:12]


def _step_generator(seed: int, step: int):
    import torch

    return torch.Generator().manual_seed((seed * 1_000_003 + step) % (2**63))


def _batch(images, labels, spec: PretrainSpec, step: int):
    """The ``step``-th batch: frames drawn with replacement, random horizontal flips and
    brightness / contrast jitter (+-25%), normalised with the ImageNet mean and std that the
    pose pipeline feeds its trunk."""
    import torch

    from robustloc.data.transforms import IMAGENET_MEAN, IMAGENET_STD

    g = _step_generator(spec.seed, step)
    idx = torch.randint(len(images), (spec.batch_size,), generator=g)
    flip = torch.rand(spec.batch_size, generator=g) < 0.5
    gain = 0.75 + 0.5 * torch.rand(spec.batch_size, 1, 1, 1, generator=g)
    contrast = 0.75 + 0.5 * torch.rand(spec.batch_size, 1, 1, 1, generator=g)
    x = images[idx].permute(0, 3, 1, 2).float() / 255.0
    y = labels[idx].long()
    x = torch.where(flip[:, None, None, None], x.flip(-1), x)
    y = torch.where(flip[:, None, None], y.flip(-1), y)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = ((x - mean) * contrast + mean * gain).clamp(0.0, 1.0)
    return _normalise(x, IMAGENET_MEAN, IMAGENET_STD), y


def _normalise(x, mean, std):
    import torch

    return (x - torch.tensor(mean).view(1, 3, 1, 1)) / torch.tensor(std).view(1, 3, 1, 1)


def evaluate(net, images, labels, batch_size: int = 64) -> dict[str, float]:
    """Mean IoU and pixel accuracy of ``net`` on uint8 ``images`` (F, H, W, 3) / ``labels``
    (F, H, W) (255 ignored), with torchmetrics."""
    import torch
    from torchmetrics.classification import MulticlassAccuracy, MulticlassJaccardIndex

    from robustloc.data.synthetic.renderer import LABELS
    from robustloc.data.transforms import IMAGENET_MEAN, IMAGENET_STD

    classes = len(LABELS)
    iou = MulticlassJaccardIndex(classes, ignore_index=255, average="macro")
    acc = MulticlassAccuracy(classes, ignore_index=255, average="micro")
    net.eval()
    with torch.no_grad():
        for lo in range(0, len(images), batch_size):
            x = images[lo:lo + batch_size].permute(0, 3, 1, 2).float() / 255.0
            pred = net(_normalise(x, IMAGENET_MEAN, IMAGENET_STD)).argmax(1)
            y = labels[lo:lo + batch_size].long()
            iou.update(pred, y)
            acc.update(pred, y)
    return {"miou": float(iou.compute()), "pixel_accuracy": float(acc.compute())}


def majority_baseline(train_labels, held_labels) -> dict[str, float]:
    """The score of predicting, at every pixel position, the class most frequent there in the
    training frames: what a network that ignores the image can reach."""
    import torch
    from torchmetrics.classification import MulticlassAccuracy, MulticlassJaccardIndex

    from robustloc.data.synthetic.renderer import LABELS

    classes = len(LABELS)
    counts = torch.stack([(train_labels == c).sum(0) for c in range(classes)])
    pred = counts.argmax(0).expand(len(held_labels), -1, -1)
    iou = MulticlassJaccardIndex(classes, ignore_index=255, average="macro")
    acc = MulticlassAccuracy(classes, ignore_index=255, average="micro")
    target = held_labels.long()
    return {"miou": float(iou(pred, target)), "pixel_accuracy": float(acc(pred, target))}


def _save_state(path: Path, net, optimizer, scheduler, step: int, digest: str) -> None:
    import torch

    from robustloc.atomic import atomic_write

    buffer = io.BytesIO()
    torch.save({"digest": digest, "step": step, "net": net.state_dict(),
                "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict()}, buffer)
    atomic_write(path, buffer.getvalue())


class PretrainLockedError(OSError):
    """Another process is pretraining this trunk into the folder; the message is one line
    naming its lock."""


def pretrain(out: str | Path, spec: PretrainSpec, corpus_root: str | Path | None = None,
             save_every: int = 100, overwrite: bool = False, progress: bool = True,
             log=print) -> Path:  # fmt: skip
    """Render the corpus (cached), train, score the held-out town, write the trunk; returns the
    path of ``synthetic-<backbone>.pth``.

    Holds ``<out>/.pretrain-<backbone>.lock`` throughout: two processes training one trunk
    would both pay for it and write each other's resumable state, so a second one raises
    :class:`PretrainLockedError` at once (an OS file lock, released however its process ends).
    """
    from filelock import FileLock, Timeout

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = FileLock(out / f".pretrain-{spec.backbone}.lock", timeout=0)
    try:
        lock.acquire()
    except Timeout:
        raise PretrainLockedError(
            f"{out}: another robustloc-pretrain is training the {spec.backbone} trunk here (it "
            f"holds {lock.lock_file}); wait for it to finish") from None
    try:
        return _pretrain(out, spec, corpus_root, save_every, overwrite, progress, log)
    finally:
        lock.release()


def _pretrain(out: Path, spec: PretrainSpec, corpus_root, save_every: int, overwrite: bool,
              progress: bool, log) -> Path:
    import platform as _platform

    import numpy as np
    import torch
    import torch.nn.functional as F
    from tqdm import tqdm

    from robustloc.atomic import atomic_write
    from robustloc.data.synthetic.corpus import check_disjoint, load_corpus, render_corpus
    from robustloc.data.synthetic.renderer import LABELS
    from robustloc.host import host
    from robustloc.models.backbone import torchvision_state_dict
    from robustloc.models.segmentation import SegmentationNet

    weights = out / f"synthetic-{spec.backbone}.pth"
    record_path = weights.with_suffix(".json")
    digest = spec.digest()
    if weights.is_file() and record_path.is_file():
        recorded = json.loads(record_path.read_text())
        if recorded.get("digest") == digest:
            log(f"robustloc-pretrain: {weights} is up to date (recipe {digest})")
            return weights
        if not overwrite:
            raise ValueError(f"{weights}: holds another recipe ({recorded.get('digest')}, this "
                             f"one is {digest}); pass --overwrite to replace it")
    corpus = spec.corpus()
    check_disjoint(corpus)
    start = time.perf_counter()
    bar = tqdm(total=corpus.towns, desc="rendering corpus towns", disable=not progress)

    def advance(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    render_corpus(corpus_root or out, corpus, progress=advance)
    bar.close()
    render_s = time.perf_counter() - start
    data = load_corpus(corpus_root or out, corpus)
    images = torch.from_numpy(data["train"]["images"])
    labels = torch.from_numpy(data["train"]["labels"])
    torch.manual_seed(spec.seed)
    net = SegmentationNet(spec.backbone, classes=len(LABELS))
    optimizer = torch.optim.AdamW(net.parameters(), lr=spec.lr, weight_decay=spec.weight_decay)
    scheduler = torch.optim.lr_scheduler.OneCycleLR(optimizer, spec.lr, total_steps=spec.steps,
                                                    pct_start=0.1)
    state_path = out / f".pretrain-{spec.backbone}-{digest}.state.pt"
    step = 0
    if state_path.is_file():
        try:
            state = torch.load(state_path, map_location="cpu", weights_only=True)
            if state.get("digest") != digest:
                raise ValueError("another recipe")
        except Exception as err:  # a state file of another version, or torn by a crash
            log(f"robustloc-pretrain: {state_path}: not resumable ({err}); starting over")
        else:
            net.load_state_dict(state["net"])
            optimizer.load_state_dict(state["optimizer"])
            scheduler.load_state_dict(state["scheduler"])
            step = int(state["step"])
            log(f"robustloc-pretrain: resuming {spec.backbone} at step {step}/{spec.steps}")
    train_start = time.perf_counter()
    net.train()
    losses = []
    with tqdm(total=spec.steps, initial=step, desc=f"pretraining {spec.backbone}",
              disable=not progress) as steps:  # fmt: skip
        while step < spec.steps:
            x, y = _batch(images, labels, spec, step)
            loss = F.cross_entropy(net(x), y, ignore_index=255)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            scheduler.step()
            step += 1
            losses.append(loss.item())
            steps.update(1)
            steps.set_postfix(loss=f"{np.mean(losses[-20:]):.3f}")
            if step % save_every == 0 and step < spec.steps:
                _save_state(state_path, net, optimizer, scheduler, step, digest)
    train_s = time.perf_counter() - train_start
    held = data["held_out"]
    held_images, held_labels = torch.from_numpy(held["images"]), torch.from_numpy(held["labels"])
    score = evaluate(net, held_images, held_labels)
    baseline = majority_baseline(labels, held_labels)
    buffer = io.BytesIO()
    torch.save(torchvision_state_dict(net.backbone), buffer)
    atomic_write(weights, buffer.getvalue())
    from robustloc.data.synthetic.generate import GENERATOR_VERSION

    record = {
        "digest": digest, "recipe": asdict(spec), "corpus": corpus.digest(),
        "generator": GENERATOR_VERSION,
        "sha256": hashlib.sha256(weights.read_bytes()).hexdigest(),
        "held_out": {"towns": list(range(corpus.towns - corpus.held_out, corpus.towns)),
                     "frames": len(held_images), **score},
        "majority_class_baseline": baseline,
        "final_train_loss": float(np.mean(losses[-50:])) if losses else None,
        "render_s": round(render_s, 1), "train_s": round(train_s, 1),
        "host": host(), "torch": torch.__version__, "python": _platform.python_version(),
    }
    atomic_write(record_path, json.dumps(record, indent=1) + "\n")
    state_path.unlink(missing_ok=True)
    log(f"robustloc-pretrain: {spec.backbone}: held-out town mIoU {score['miou']:.3f}, pixel "
        f"accuracy {score['pixel_accuracy']:.3f} (majority class per pixel: "
        f"{baseline['miou']:.3f} / {baseline['pixel_accuracy']:.3f}); {step} steps in "
        f"{train_s:.0f} s, corpus {render_s:.0f} s")
    log(f"robustloc-pretrain: wrote {weights} and {record_path}")
    return weights


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="robustloc-pretrain",
        description="Pretrain a ResNet trunk for semantic segmentation on procedural towns that "
        "no built-in scene uses (a pose-free stand-in for ImageNet); model.weights=synthetic "
        "loads the result.")
    p.add_argument("--out", default=None,
                   help="folder of the trunk (default: $ROBUSTLOC_PRETRAINED_DIR or "
                        "data/pretrained)")  # fmt: skip
    p.add_argument("--corpus-root", help="where the corpus is rendered (default: --out)")
    p.add_argument("--backbone", default="resnet18", choices=sorted(RECIPE_IMAGE_SIZE))
    p.add_argument("--image-size", type=int,
                   help="short side of the corpus frames (default: 64 for resnet18, 128 else)")
    p.add_argument("--towns", type=int, default=PretrainSpec.towns,
                   help=f"corpus towns, the last held out ({PretrainSpec.towns})")
    p.add_argument("--frames", type=int, default=PretrainSpec.frames,
                   help=f"labelled frames per town ({PretrainSpec.frames})")
    p.add_argument("--steps", type=int, default=PretrainSpec.steps)
    p.add_argument("--batch-size", type=int, default=PretrainSpec.batch_size)
    p.add_argument("--lr", type=float, default=PretrainSpec.lr)
    p.add_argument("--seed", type=int, default=PretrainSpec.seed)
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    p.add_argument("--save-every", type=int, default=100,
                   help="steps between resumable state files (100)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a trunk of another recipe")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``robustloc-pretrain``; returns the exit status."""
    args = _parser().parse_args(argv)
    import os

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    out = args.out or os.environ.get("ROBUSTLOC_PRETRAINED_DIR") or "data/pretrained"
    try:
        spec = PretrainSpec(args.backbone, args.towns, args.frames,
                            args.image_size or RECIPE_IMAGE_SIZE[args.backbone],
                            steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                            seed=args.seed)  # fmt: skip
        if spec.steps < 1 or spec.batch_size < 1:
            raise ValueError(f"--steps and --batch-size must be >= 1, got {spec.steps}, "
                             f"{spec.batch_size}")
        pretrain(out, spec, args.corpus_root, save_every=args.save_every,
                 overwrite=args.overwrite, progress=not args.no_progress)
    except (OSError, ValueError) as err:
        print(f"robustloc-pretrain: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("robustloc-pretrain: interrupted; run the same command again to resume",
              file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
