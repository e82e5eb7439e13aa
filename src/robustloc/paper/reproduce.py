"""``python -m robustloc.paper.reproduce``: every table of the paper, end to end.

``make reproduce-tables`` calls it (through ``scripts/reproduce_tables.sh``).

1. Data. ``smoke`` and ``cpu``: render the synthetic scenes (cached; see
   :func:`prepare_synthetic_data` for each scale's size and length) and the perturbed copies of
   ``synth_robotcar``'s test traversals; ``paper``: check that ``$DATA_ROOT`` holds every scene the
   sweeps read and name the ``robustloc-prepare`` command for each one that is missing.
2. Sweeps. For each sweep config ``experiments/sweep/<scale>/<name>.yaml``, the cells that the
   tables read and that have no finished (``status: ok``) run yet are launched as Hydra multiruns
   of the training app (``python -m robustloc.training.train -m --config-dir experiments
   +sweep=<scale>/<name> <key>=<v1>,<v2>``, with ``seed=0,1,2`` at the cpu scale); a finished
   cell is never trained again, a failed or unfinished one is tried again. Runs land in
   ``$SWEEPS_DIR/<scale>/<name>/<override_dirname>``.
3. Speed. The forward timing of ``benchmarks/bench_network.py`` on this machine, written to
   ``$SWEEPS_DIR/<scale>/frames/benchmark.json`` (kept once it succeeded; ``--bench`` re-measures).
4. Tables. :func:`robustloc.paper.render.write_tables` into ``--out`` (default ``tables/<scale>``).

The scale is ``--scale``, else ``$SCALE``, else ``paper`` when ``$DATA_ROOT`` is set and ``smoke``
when it is not.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from omegaconf import OmegaConf

from robustloc.atomic import atomic_write
from robustloc.models.backbone import DEFAULT_PRETRAINED_DIR
from robustloc.options import add_deprecated
from robustloc.paper import plan, published, render
from robustloc.paper.provenance import code_version, platform
from robustloc.paper.published import SCALES, RunCell, Scale
from robustloc.paper.sweeps import WEIGHTS_KEY, RunRecord, SweepResults, trunk_weights

REPO = Path(__file__).resolve().parents[3]
#: The paper-table sweeps (``--experiments``'s default): $ROBUSTLOC_EXPERIMENTS, or the clone's
#: own ``experiments/`` (an installed wheel has none: point either at a clone's folder).
EXPERIMENTS = Path(os.environ.get("ROBUSTLOC_EXPERIMENTS", REPO / "experiments"))
CONF = Path(__file__).resolve().parents[1] / "conf"

#: Synthetic scenes that the smoke-scale data configs read, rendered by robustloc.data.synthetic.
SMOKE_SCENES = ("synth_robotcar", "synth_loop", "synth_loop_hard")
#: Perturbed scenes per scale: name -> (source scene, robustloc.data.prepare.perturb preset).
PERTURBED: dict[Scale, dict[str, tuple[str, str]]] = {
    "smoke": {"synth_robotcar_medium": ("synth_robotcar", "medium"),
              "synth_robotcar_hard": ("synth_robotcar", "hard")},
    "cpu": {"synth_loop_perturbed_medium": ("synth_loop", "medium"),
            "synth_loop_perturbed_hard": ("synth_loop", "hard")},
}
#: Shorter side of the rendered smoke scenes: the size experiments/scale/smoke.yaml feeds the net.
SMOKE_RENDER_SIZE = 48
#: Frames rendered per smoke traversal (its first ~50 m): small enough that every validation and
#: test window is scored in seconds.
SMOKE_MAX_FRAMES = 160
#: The cpu scale's scenes: 64 px (experiments/scale/cpu.yaml), the first ~300 m of each training
#: traversal and ~250 m of each test traversal, so that the test road lies inside the trained
#: stretch (pose regression does not extrapolate), drawn procedurally (no file from elsewhere).
CPU_RENDER_SIZE = 64
CPU_TRAIN_FRAMES = 1000
CPU_TEST_FRAMES = 850


#: Where each scale's data lies: (environment variable, default).
DATA_ROOTS: dict[Scale, tuple[str, str]] = {
    "smoke": ("SMOKE_DATA_ROOT", "data/smoke"),
    "cpu": ("CPU_DATA_ROOT", "data/cpu"),
    "paper": ("DATA_ROOT", "data"),
}


def choose_scale(arg: str | None, env: Mapping[str, str]) -> tuple[Scale, str]:
    """The scale to run and why it was chosen."""
    if arg:
        return arg, "--scale"  # type: ignore[return-value]
    if env.get("SCALE"):
        if env["SCALE"] not in SCALES:
            raise ValueError(f"SCALE={env['SCALE']!r}: expected one of {', '.join(SCALES)}")
        return env["SCALE"], "$SCALE"  # type: ignore[return-value]
    if env.get("DATA_ROOT"):
        return "paper", "$DATA_ROOT is set and $SCALE is not"
    return "smoke", "no real data given ($DATA_ROOT unset)"


def data_config(name: str, experiments: Path = EXPERIMENTS) -> dict:
    """The data config ``name`` (``conf/data`` first, then ``<experiments>/data``),
    uninterpolated."""
    for folder in (CONF / "data", experiments / "data"):
        path = folder / f"{name}.yaml"
        if path.is_file():
            return OmegaConf.to_container(OmegaConf.load(path), resolve=False)  # type: ignore
    raise FileNotFoundError(f"data config {name!r}: neither conf/data/{name}.yaml nor "
                            f"experiments/data/{name}.yaml exists")


def data_configs(scale: Scale) -> list[str]:
    """Every data config that the sweeps of ``scale`` read, in table order."""
    names: list[str] = []
    for sweep in plan.sweep_names():
        for cell in plan.sweep_cells(sweep, scale):
            name = cell.get("data") or published.SCENES[published.SWEEP_SCENES[sweep]][scale]
            if name not in names:
                names.append(name)
    return names


def missing_sequences(root: Path, names: Sequence[str],
                      experiments: Path = EXPERIMENTS) -> list[tuple[str, Path]]:
    """(data config, sequence folder) for every sequence that is not prepared under ``root``."""
    from robustloc.data.layout import is_complete

    out = []
    for name in names:
        cfg = data_config(name, experiments)
        for seq in list(cfg["train_sequences"]) + list(cfg["test_sequences"]):
            path = root / str(cfg["scene"]) / str(seq)
            if not is_complete(path):
                out.append((name, path))
    return out


def prepare_synthetic_data(root: Path, scale: Scale, experiments: Path = EXPERIMENTS) -> None:
    """Render the synthetic scenes of ``scale`` (cached) and perturb the test traversals of
    :data:`PERTURBED`'s sources: 48 px and 160 frames a traversal at smoke scale,
    :data:`CPU_RENDER_SIZE` px and :data:`CPU_TRAIN_FRAMES` / :data:`CPU_TEST_FRAMES` procedural
    frames at cpu scale, and at cpu scale the pretrained trunk (``robustloc-pretrain``'s default
    ResNet18 recipe, cached)."""
    from robustloc.data.layout import META_FILE
    from robustloc.data.prepare.perturb import perturb_scene
    from robustloc.data.synthetic import generate_scene
    from robustloc.data.synthetic.scenes import SPLITS

    for scene in SMOKE_SCENES:
        print(f"[data] {scene} -> {root / scene}", flush=True)
        # The scale's root is ours alone: a scene rendered by another generator version or with
        # other settings is rendered again (a matching one stays cached).
        if scale == "smoke":
            generate_scene(root, scene, image_size=SMOKE_RENDER_SIZE,
                           max_frames=SMOKE_MAX_FRAMES, overwrite=True)
            continue
        train, test = SPLITS[scene]
        for sequences, frames in ((train, CPU_TRAIN_FRAMES), (test, CPU_TEST_FRAMES)):
            generate_scene(root, scene, image_size=CPU_RENDER_SIZE, sequences=list(sequences),
                           max_frames=frames, overwrite=True, procedural=True)
    for scene, (source, preset) in PERTURBED[scale].items():
        test = [str(s) for s in data_config(scene, experiments)["test_sequences"]]
        for seq in test:
            copy, original = root / scene / seq / META_FILE, root / source / seq / META_FILE
            if copy.is_file() and original.stat().st_mtime > copy.stat().st_mtime:
                shutil.rmtree(copy.parent)  # its source was rendered again since
        print(f"[data] {scene}: {preset} perturbation of {source} {', '.join(test)}", flush=True)
        perturb_scene(root, source, scene, test, preset=preset, workers=1)
    if scale == "cpu":
        # The cpu scale fine-tunes the trunk robustloc-pretrain makes (cached by its recipe).
        from robustloc.training.pretrain import PretrainSpec, pretrain

        out = os.environ.get("ROBUSTLOC_PRETRAINED_DIR") or DEFAULT_PRETRAINED_DIR
        print(f"[data] the pretrained resnet18 trunk -> {out}", flush=True)
        pretrain(out, PretrainSpec("resnet18"))


def _prepare_hint(scene: str, root: Path) -> str:
    if scene.startswith("4seasons"):
        return f"robustloc-prepare 4seasons --root {root} ..."
    for preset in ("medium", "hard"):
        if scene.endswith(f"_{preset}"):
            return (f"robustloc-prepare perturb --root {root} --scene "
                    f"{scene.removesuffix('_' + preset)} --preset {preset} --sequences <test>")
    return f"robustloc-prepare robotcar --root {root} --models <camera models> ..."


def check_paper_data(root: Path, experiments: Path = EXPERIMENTS) -> list[str]:
    """One line per scene with unprepared sequences that the paper-scale sweeps read."""
    by_scene: dict[str, list[str]] = {}
    for _, path in missing_sequences(root, data_configs("paper"), experiments):
        names = by_scene.setdefault(path.parent.name, [])
        if path.name not in names:
            names.append(path.name)
    return [f"{root / scene}: {', '.join(seqs)} not prepared ({_prepare_hint(scene, root)}; "
            "see docs/tables.md)" for scene, seqs in by_scene.items()]


def pending_cells(sweep: str, scale: Scale, results: SweepResults) -> list[dict[str, str]]:
    """The runs of ``sweep`` (a cell's overrides, with ``seed`` where runs repeat) that have not
    finished yet."""
    out = []
    for job in plan.sweep_runs(sweep, scale):
        select = {k: v for k, v in job.items() if k != "seed"}
        run = results.find(RunCell(sweep, {scale: select}, "mean"), job.get("seed"))
        if not (isinstance(run, RunRecord) and run.status == "ok" and run.test):
            out.append(job)
    return out


def overridden_weights(overrides: Sequence[str]) -> str | None:
    """The trunk weights that extra overrides choose (``trunk=scratch`` -> ``none``,
    ``model.weights=...``), None where they choose none: the cells those runs fill."""
    weights = None
    for text in overrides:
        key, _, value = text.partition("=")
        key = key.lstrip("+~")
        if key == "trunk":
            weights = trunk_weights(value)
        elif key == WEIGHTS_KEY:
            weights = value
    return weights


def _is_product(cells: Sequence[Mapping[str, str]], keys: Sequence[str]) -> bool:
    values = [list(dict.fromkeys(c[k] for c in cells)) for k in keys]
    combos = {tuple(c[k] for k in keys) for c in cells}
    return len(combos) == len(cells) == math.prod(len(v) for v in values)


def launch_groups(cells: Sequence[Mapping[str, str]]) -> list[dict[str, list[str]]]:
    """Multirun sweeps (``key -> values``) covering exactly ``cells``, few and large: cells with
    the same keys form one sweep when they are a full product of their values; otherwise they
    are split by the values of one key (the one with the fewest) and each part is grouped
    again, down to single cells."""
    by_keys: dict[tuple[str, ...], list[Mapping[str, str]]] = {}
    for cell in cells:
        by_keys.setdefault(tuple(sorted(cell)), []).append(cell)
    groups: list[dict[str, list[str]]] = []
    for keys, members in by_keys.items():
        groups += _product_groups(members, keys)
    return groups


def _product_groups(cells: Sequence[Mapping[str, str]], keys: Sequence[str]
                    ) -> list[dict[str, list[str]]]:
    if _is_product(cells, keys):
        return [{k: list(dict.fromkeys(c[k] for c in cells)) for k in keys}]
    counts = {k: len({c[k] for c in cells}) for k in keys}
    split = min((k for k in keys if counts[k] > 1), key=lambda k: counts[k])
    out: list[dict[str, list[str]]] = []
    for value in dict.fromkeys(c[split] for c in cells):
        out += _product_groups([c for c in cells if c[split] == value], keys)
    return out


def sweep_command(scale: Scale, sweep: str, group: Mapping[str, Sequence[str]],
                  launcher: str, extra: Sequence[str],
                  experiments: Path = EXPERIMENTS) -> list[str]:
    """The Hydra multirun command line of one group of cells (the retrieval app for the
    ``retrieval`` sweep, the training app for the others)."""
    app = "robustloc.training.retrieval" if sweep == "retrieval" else "robustloc.training.train"
    cmd = [sys.executable, "-m", app, "-m", "--config-dir", str(experiments),
           f"+sweep={scale}/{sweep}"]
    cmd += [f"{key}={','.join(values)}" for key, values in group.items()]
    if launcher != "basic":
        cmd.append(f"hydra/launcher={launcher}")
    return cmd + list(extra)


def run_benchmark(out: Path, device: str, repeats: int) -> dict:
    """Table 6's speed row: for each frame count, 1000 / the median eval-mode forward latency (ms)
    of one window (batch 1) of the paper's model (ResNet34, 128 x 128 px), timed by
    :class:`robustloc.paper.speed.Case` (the forward-pass measurement of
    ``benchmarks/bench_network.py``, without its training-step and backbone-only timings) on this
    machine. Writes and returns ``benchmark.json`` as
    :class:`robustloc.paper.published.BenchCell` reads it."""
    command = (f"robustloc.paper.speed.Case('robustloc', 'resnet34', N, 128, '{device}')"
               f".forward, median of {repeats} after one warm-up")
    record: dict = {"status": "failed", "error": None, "device": device, "command": command,
                    "iters_per_s": {}, "forward_ms": {}}
    try:
        import torch

        from robustloc.paper.speed import Case

        for n in published.FRAME_COUNTS:
            case = Case("robustloc", "resnet34", n, 128, device)
            case.forward()  # warm-up
            ms = statistics.median(case.timed(case.forward) for _ in range(repeats))
            record["forward_ms"][str(n)] = ms
            record["iters_per_s"][str(n)] = 1000.0 / ms
            print(f"[speed] {n} frames: {ms:.1f} ms per window", flush=True)
        threads = f", {torch.get_num_threads()} torch threads" if device == "cpu" else ""
        name = torch.cuda.get_device_name(device) if device.startswith("cuda") else platform()
        record.update(status="ok", device=f"{device} ({name}{threads})")
    except Exception as exc:  # recorded in the table's note, the other tables are unaffected
        record["error"] = f"{type(exc).__name__}: {exc}"
    atomic_write(out, json.dumps(record, indent=2) + "\n")
    return record


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m robustloc.paper.reproduce",
        description="Run the sweeps of every paper table (only the cells not yet finished), the "
        "speed benchmark, and write the tables beside the paper's numbers.",
    )
    parser.add_argument("--scale", choices=SCALES, default=None,
                        help="smoke (synthetic, minutes on a CPU), cpu (synthetic evidence with "
                        "seeds, hours on a CPU) or paper (real data, GPUs); "
                        "default: $SCALE, else paper if $DATA_ROOT is set, else smoke")
    parser.add_argument("--sweeps-root", type=Path,
                        default=Path(os.environ.get("SWEEPS_DIR", "sweeps")),
                        help="root of the sweep outputs of every scale (default: $SWEEPS_DIR or "
                        "sweeps); runs go to <root>/<scale>/<sweep>/, the folder that "
                        "robustloc-tables --sweeps reads")
    add_deprecated(parser, "--sweeps-dir", "--sweeps-root", "sweeps_root", type=Path)
    parser.add_argument("--out", type=Path, default=None,
                        help="where the tables go (default: tables/<scale>)")
    parser.add_argument("--only", action="append", choices=plan.sweep_names(), metavar="SWEEP",
                        help="run only this sweep (repeatable; the tables are still all written)")
    parser.add_argument("--launcher", default="basic",
                        help="Hydra launcher: basic (default), joblib, submitit_slurm, slurm_gpu")
    parser.add_argument("--bench-device", default=None,
                        help="device of the speed benchmark (default: cuda at paper, else cpu)")
    parser.add_argument("--bench", action="store_true", help="re-measure the speed even if done")
    parser.add_argument("--bench-repeats", type=int, default=None,
                        help="timed calls per frame count (default: 20 at paper, else 3)")
    parser.add_argument("--experiments", type=Path, default=EXPERIMENTS,
                        help="the folder of the sweep configs (a clone's experiments/; default: "
                        "$ROBUSTLOC_EXPERIMENTS, else this clone's: %(default)s)")
    parser.add_argument("--no-data", action="store_true", help="skip the data step")
    parser.add_argument("--dry-run", action="store_true",
                        help="print what would run (data check, commands) and run nothing")
    parser.add_argument("overrides", nargs="*",
                        help="extra Hydra overrides for every job (e.g. trainer=ddp)")
    args = parser.parse_args(argv)
    try:
        scale, why = choose_scale(args.scale, os.environ)
    except ValueError as exc:
        parser.error(str(exc))
    experiments = args.experiments
    if not (experiments / "sweep").is_dir():
        parser.error(f"--experiments {experiments}: no sweep/ folder of sweep configs (pass a "
                     "clone's experiments/ folder, or set $ROBUSTLOC_EXPERIMENTS to it)")
    sweeps = args.sweeps_root / scale
    out = args.out or Path("tables") / scale
    data_root = Path(os.environ.get(*DATA_ROOTS[scale]))
    print(f"robustloc.paper.reproduce: scale {scale} ({why}); data {data_root}; runs {sweeps}; "
          f"tables {out}", flush=True)
    if scale in render.SCALE_WARNINGS:
        print(f"NOTE: {render.SCALE_WARNINGS[scale]}", flush=True)
    start = time.monotonic()

    if not args.no_data:
        if scale != "paper" and not args.dry_run:
            try:
                prepare_synthetic_data(data_root, scale, experiments)
            except OSError as exc:  # another writer's lock, a full disk: its message names the path
                print(f"robustloc.paper.reproduce: error: {exc}", file=sys.stderr, flush=True)
                return 2
        elif scale == "paper":
            for line in check_paper_data(data_root, experiments):
                print(f"[data] missing: {line}", flush=True)

    env = {**os.environ, "SWEEPS_DIR": str(args.sweeps_root)}
    if scale != "paper":
        env[DATA_ROOTS[scale][0]] = str(data_root)
    try:
        weights = overridden_weights(args.overrides)
    except ValueError as exc:
        parser.error(str(exc))
    results = SweepResults(sweeps, scale, weights)
    for sweep in args.only or plan.sweep_names():
        todo = pending_cells(sweep, scale, results)
        total = len(plan.sweep_runs(sweep, scale))
        if not todo:
            print(f"[sweep] {scale}/{sweep}: all {total} runs finished, skipped", flush=True)
            continue
        print(f"[sweep] {scale}/{sweep}: {len(todo)} of {total} runs to run", flush=True)
        for group in launch_groups(todo):
            cmd = sweep_command(scale, sweep, group, args.launcher, args.overrides, experiments)
            print("  $ " + shlex.join(["python", *cmd[1:]]), flush=True)
            if args.dry_run:
                continue
            t0 = time.monotonic()
            proc = subprocess.run(cmd, env=env, cwd=Path.cwd())
            status = "done" if proc.returncode == 0 else f"exit {proc.returncode}"
            print(f"  {status} in {time.monotonic() - t0:.0f} s", flush=True)
        results = SweepResults(sweeps, scale, weights)

    bench_file = sweeps / "frames" / "benchmark.json"
    bench = results.bench("frames")
    if args.dry_run:
        print(f"[speed] would write {bench_file}", flush=True)
    elif args.bench or not isinstance(bench, dict):
        device = args.bench_device or ("cuda" if scale == "paper" else "cpu")
        repeats = args.bench_repeats or (20 if scale == "paper" else 3)
        record = run_benchmark(bench_file, device, repeats)
        print(f"[speed] {record['status']}: {record['error'] or bench_file}", flush=True)

    if not args.dry_run:
        command = " ".join(["python -m robustloc.paper.reproduce",
                            shlex.join(argv if argv is not None else sys.argv[1:])]).strip()
        provenance = f"Written by `{command}` at {code_version()} on {platform()}."
        try:
            filled = render.write_tables(results, out, scale, provenance=provenance)
        except render.MixedRuns as exc:
            print(f"robustloc.paper.reproduce: no tables written: {exc}", flush=True)
            return 2
        for f in filled:
            total = len(f.table.cells_at(scale))
            print(f"[table] {f.table.number} {f.table.key}: {f.filled}/{total} cells "
                  f"-> {out / (f.table.key + '.md')}", flush=True)
        print(f"robustloc.paper.reproduce: {time.monotonic() - start:.0f} s; all tables in "
              f"{out / 'tables.md'} and {out / 'tables.tex'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
