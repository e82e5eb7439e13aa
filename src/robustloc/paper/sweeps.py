"""Reading sweep outputs back: one :class:`RunRecord` per Hydra run folder.

Sweep outputs are Hydra multirun folders, one per sweep config ``experiments/sweep/<scale>/<name>
.yaml``, laid out ``<sweeps>/<name>/<override_dirname>/`` with ``results.json`` (the training
app's ``{"status", "error", "overrides", "val", "test", "best_ckpt"}``) and ``.hydra/overrides
.yaml``. A run is found by its overrides: the run of sweep ``scale/name`` whose values of the keys
that the sweep varies equal the cell's. Runs of no sweep config (a plain ``robustloc-train -m``)
anywhere under the folder are found by their own config instead: the group choices that the
cell's sweep composes to, with the cell's own, and the cell's values (:func:`run_identity`);
such a cell says it comes from a run outside the sweeps. A cell whose run failed, never finished
or is absent is a :class:`Missing` with the reason. Besides the numbers, each run's
:class:`RunInfo` (host, trunk weights, own test, the image-blind constant) is what the tables
check and judge runs by.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml

from robustloc.paper.published import (
    METRIC_KEYS,
    BenchCell,
    Cell,
    RunCell,
    Scale,
    seeds_of,
    sweep_keys,
)


@dataclass(frozen=True)
class RunInfo:
    """What a table needs to know of one run beyond its numbers: ``host`` (results.json's
    ``{"cpu", "torch_threads", ...}``, None where not recorded), ``weights`` (the trunk's
    initial weights, ``model.weights``: ``none`` from scratch, ``imagenet``, ...), ``own`` (the
    test metrics of its own test set) and ``constant`` (the image-blind constant's metrics on
    that test set: robustloc.training.mean_pose with the median position)."""

    host: Mapping[str, object] | None = None
    weights: str | None = None
    own: Mapping[str, float] | None = None
    constant: Mapping[str, float] | None = None

    def host_key(self) -> tuple[str, int] | None:
        """(CPU model, torch threads), the pair that seeded numbers depend on."""
        if not self.host:
            return None
        return str(self.host.get("cpu")), int(self.host.get("torch_threads") or 0)


def describe_host(key: tuple[str, int] | None) -> str:
    """``"<cpu>, <n> torch thread(s)"``, or ``"host not recorded"``."""
    if key is None:
        return "host not recorded"
    return f"{key[0]}, {key[1]} torch thread{'s' if key[1] != 1 else ''}"


@dataclass(frozen=True)
class RunRecord:
    """One Hydra run folder: its overrides (``key -> value``, ``+``/``++`` dropped), outcome
    (``ok``, ``failed``, ``unfinished``: no ``results.json``, ``unreadable``), error text, the
    test metrics of ``results.json`` and those of its ``extra_tests`` (name -> metrics)."""

    run_dir: Path
    overrides: dict[str, str]
    status: str
    error: str | None
    test: dict[str, float] | None
    mtime: float
    extra: dict[str, dict[str, float]] | None = None
    info: RunInfo = RunInfo()
    #: For a run of no ``+sweep=``: its config's group choices and values (:func:`run_identity`).
    identity: dict[str, str] | None = None

    def metrics(self, test: str | None) -> dict[str, float] | None:
        """The test metrics of the run's own test (``test`` None) or of an extra test set."""
        if test is None:
            return self.test
        entry = (self.extra or {}).get(test)
        return entry if isinstance(entry, Mapping) else None


def parse_override(text: str) -> tuple[str, str]:
    """``"+data.n_frames=3"`` -> ``("data.n_frames", "3")``; raises ValueError if no ``=``.
    Booleans are lower case (a sweep over ``false,true`` records ``False`` / ``True``)."""
    key, sep, value = text.partition("=")
    if not sep:
        raise ValueError(f"override {text!r} is not of the form key=value")
    return key.lstrip("+~"), value.lower() if value in ("True", "False") else value


def _read_overrides(run_dir: Path, results: Mapping | None) -> dict[str, str]:
    path = run_dir / ".hydra" / "overrides.yaml"
    if path.is_file():
        items = yaml.safe_load(path.read_text()) or []
    elif results is not None:
        items = results.get("overrides") or []
    else:
        items = []
    if not isinstance(items, list):
        raise ValueError(f"{path}: expected a YAML list of key=value overrides")
    return dict(parse_override(str(item)) for item in items)


def _weights(run_dir: Path) -> str | None:
    """``model.weights`` of the run's Hydra config (``.hydra/config.yaml``, where Hydra keeps the
    interpolation ``${trunk.weights}`` unresolved), if it has one."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    path = run_dir / ".hydra" / "config.yaml"
    try:
        cfg = yaml.safe_load(path.read_text()) if path.is_file() else None
    except (OSError, yaml.YAMLError):
        return None
    model = cfg.get("model") if isinstance(cfg, dict) else None
    if not isinstance(model, dict) or model.get("weights") is None:
        return None
    try:
        value = OmegaConf.create(cfg).model.weights
    except OmegaConfBaseException:  # an interpolation of the job's runtime (hydra:, oc.env)
        value = model["weights"]
    return None if value is None else str(value)


def _info(results: Mapping, run_dir: Path) -> RunInfo:
    constant = results.get("constant")
    constant = constant.get("all") if isinstance(constant, Mapping) else None
    host = results.get("host")
    own = results.get("test")
    return RunInfo(host if isinstance(host, Mapping) else None, _weights(run_dir),
                   own if isinstance(own, Mapping) else None,
                   constant if isinstance(constant, Mapping) else None)


def read_run(run_dir: Path) -> RunRecord:
    """Read one run folder (never raises on a broken run: it becomes ``unreadable``)."""
    results_path = run_dir / "results.json"
    results: dict | None = None
    status, error, test, extra = "unfinished", "no results.json", None, None
    info = RunInfo()
    mtime = (run_dir / ".hydra").stat().st_mtime if (run_dir / ".hydra").exists() else 0.0
    if results_path.is_file():
        mtime = results_path.stat().st_mtime
        try:
            results = json.loads(results_path.read_text())
            if not isinstance(results, dict):
                raise ValueError("expected a JSON object")
        except ValueError as exc:
            status, error = "unreadable", f"{results_path.name} is not valid JSON ({exc})"
            results = None
        else:
            status = str(results.get("status"))
            error = results.get("error")
            test = results.get("test")
            extra = {str(name): entry.get("test") for name, entry in
                     (results.get("extra_tests") or {}).items() if isinstance(entry, Mapping)}
            info = _info(results, run_dir)
            if status not in ("ok", "failed"):
                status, error = "unreadable", f"results.json status {status!r} is not ok/failed"
    try:
        overrides = _read_overrides(run_dir, results)
    except (ValueError, yaml.YAMLError) as exc:
        return RunRecord(run_dir, {}, "unreadable", str(exc).splitlines()[0], None, mtime)
    identity = None if "sweep" in overrides else run_identity(run_dir, overrides)
    return RunRecord(run_dir, overrides, status, error, test, mtime, extra, info,
                     identity)


#: The config value that says where a run's trunk started (``none`` from scratch, ``synthetic``,
#: ``imagenet``, a file): part of every cell's identity.
WEIGHTS_KEY = "model.weights"

#: The config groups that say which experiment a run is (``loss`` follows ``model``).
IDENTITY_GROUPS = ("data", "model", "graph", "rotation", "diffusion_stage", "ablation",
                   "augmentation", "trunk")


def run_identity(run_dir: Path, overrides: Mapping[str, str]) -> dict[str, str] | None:
    """What experiment a run of no sweep config is, from its own config: the Hydra group choices
    (``.hydra/hydra.yaml``'s ``hydra.runtime.choices``) and, as dotted keys, the values of its
    ``.hydra/config.yaml`` (looked up on demand by :meth:`SweepResults.find`: here only
    ``seed`` and the overrides); None without those files."""
    try:
        hydra = yaml.safe_load((run_dir / ".hydra" / "hydra.yaml").read_text()) or {}
        config = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text()) or {}
        choices = hydra["hydra"]["runtime"]["choices"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None
    out = {str(k): str(v) for k, v in (choices or {}).items() if not str(k).startswith("hydra/")}
    out.update({f"config:{k}": v for k, v in _flat_config(config).items()})
    out.update(overrides)
    return out


def _flat_config(node: object, prefix: str = "") -> dict[str, str]:
    if isinstance(node, dict):
        out: dict[str, str] = {}
        for key, value in node.items():
            out.update(_flat_config(value, f"{prefix}{key}."))
        return out
    text = str(node)
    return {prefix[:-1]: text.lower() if text in ("True", "False") else text}


def read_runs(sweep_dir: Path) -> list[RunRecord]:
    """Every run folder below ``sweep_dir`` (a folder holding ``results.json`` or ``.hydra``)."""
    if not sweep_dir.is_dir():
        return []
    dirs = {p.parent for p in sweep_dir.rglob("results.json")}
    dirs |= {p.parent.parent for p in sweep_dir.rglob(".hydra/overrides.yaml")}
    return sorted((read_run(d) for d in dirs), key=lambda r: str(r.run_dir))


@dataclass(frozen=True)
class Missing:
    """A cell we could not fill, and why."""

    reason: str


def _summary(text: object) -> str:
    """One line of an error text: the exception line of a traceback, else the first line."""
    lines = [line.strip() for line in str(text or "").strip().splitlines() if line.strip()]
    if not lines:
        return ""
    return lines[-1] if lines[0].startswith("Traceback") else lines[0]


def _describe(select: Mapping[str, str]) -> str:
    return " ".join(f"{k}={v}" for k, v in sorted(select.items())) or "(defaults)"


class SweepResults:
    """The outputs under ``sweeps_root`` (one folder per sweep), read once, looked up by cell."""

    def __init__(self, sweeps_root: Path, scale: Scale, weights: str | None = None) -> None:
        self.root = Path(sweeps_root)
        self.scale = scale
        #: The trunk's initial weights (``model.weights``) a run must have to fill a cell; None:
        #: those its sweep config composes to (the scale's ``trunk``). Runs that differ only in
        #: the trunk (``trunk=scratch`` beside the default) are different cells.
        self.weights = weights
        self._runs: dict[str, list[RunRecord]] = {}
        self._plain: list[RunRecord] | None = None
        self._expected: dict[str, dict[str, str] | None] = {}

    def plain_runs(self) -> list[RunRecord]:
        """The runs anywhere under the root that no sweep config made (a plain ``-m``)."""
        if self._plain is None:
            self._plain = [r for r in read_runs(self.root) if r.identity is not None]
        return self._plain

    def _sweep_choices(self, sweep: str) -> dict[str, str] | None:
        """The group choices of sweep ``scale/sweep`` as its config composes them (None where
        the sweep configs are not found)."""
        if sweep not in self._expected:
            self._expected[sweep] = _compose_choices(f"{self.scale}/{sweep}")
        return self._expected[sweep]

    def _plain_matches(self, sweep: str, want: Mapping[str, str]) -> list[RunRecord]:
        """Plain runs whose own config is the experiment of the cell: the sweep's group choices
        with the cell's, and the cell's other keys (``data.n_frames``, ``seed``) as values."""
        runs = self.plain_runs()
        base = self._sweep_choices(sweep) if runs else None
        if base is None:
            return []
        expected = {g: base.get(g) for g in IDENTITY_GROUPS}
        expected.update({k: v for k, v in want.items() if "." not in k and k != "seed"})
        values = {k: v for k, v in want.items() if "." in k or k == "seed"}

        def matches(run: RunRecord) -> bool:
            ident = run.identity or {}
            return (all(ident.get(g) == v for g, v in expected.items() if v is not None)
                    and all(ident.get(k, ident.get(f"config:{k}")) == v
                            for k, v in values.items()))

        return [r for r in runs if matches(r)]

    def runs(self, sweep: str) -> list[RunRecord]:
        if sweep not in self._runs:
            self._runs[sweep] = read_runs(self.root / sweep)
        return self._runs[sweep]

    def _rel(self, path: Path) -> str:
        try:
            return str(path.relative_to(self.root))
        except ValueError:
            return str(path)

    def find(self, cell: RunCell, seed: str | None = None) -> RunRecord | Missing:
        """The run that holds ``cell`` (with ``seed`` at the scales that repeat runs): the newest
        ``ok`` run matching it, else the newest other."""
        sweep = cell.sweep_at(self.scale)
        sweep_dir = self.root / sweep
        want = dict(cell.select[self.scale])
        keys = sweep_keys(sweep, self.scale)
        if seed is not None:
            want["seed"] = seed
        sweep_id = f"{self.scale}/{sweep}"
        matches = [
            r
            for r in (self.runs(sweep) if sweep_dir.is_dir() else [])
            if r.overrides.get("sweep") == sweep_id
            and {k: v for k, v in r.overrides.items() if k in keys} == want
        ]
        if not matches:
            matches = self._plain_matches(sweep, want)
        weights = self.weights or (self._sweep_choices(sweep) or {}).get(WEIGHTS_KEY)
        if weights is not None:
            # Runs that record no weights (written before they were recorded) match any.
            kept = [r for r in matches if r.info.weights in (None, weights)]
            if matches and not kept:
                want = {**want, WEIGHTS_KEY: weights}
            matches = kept
        if not matches and not sweep_dir.is_dir():
            return Missing(f"not run: {self._rel(sweep_dir)}/ does not exist "
                           f"(sweep {sweep_id} has not been run)")
        if not matches:
            return Missing(f"not run: no run of sweep {sweep_id} with {_describe(want)} in "
                           f"{self._rel(sweep_dir)}/")
        ok = [r for r in matches if r.status == "ok"]
        return max(ok or matches, key=lambda r: r.mtime)

    def numbers(self, cell: RunCell, seed: str | None = None) -> tuple[float, ...] | Missing:
        """The test errors that ``cell`` shows (``METRIC_KEYS[cell.metric]``) from one run."""
        run = self.find(cell, seed)
        if isinstance(run, Missing):
            return run
        where = self._rel(run.run_dir)
        if run.status == "failed":
            return Missing(f"run failed: {_summary(run.error) or 'no error message'} ({where})")
        if run.status == "unfinished":
            return Missing(f"run did not finish: no results.json ({where})")
        if run.status != "ok":
            return Missing(f"run unreadable: {run.error} ({where})")
        test = cell.test_at(self.scale)
        metrics = run.metrics(test)
        if not isinstance(metrics, Mapping):
            what = f"metrics of the extra test set {test}" if test else "test metrics"
            return Missing(f"run has no {what} ({where})")
        out = []
        for key in METRIC_KEYS[cell.metric]:
            value = metrics.get(key)
            if not isinstance(value, int | float):
                return Missing(f"run has no test metric {key} ({where})")
            out.append(float(value))
        return tuple(out)

    def seed_runs(self, cell: RunCell) -> dict[str, RunInfo]:
        """``{seed: RunInfo}`` of the runs behind :meth:`seed_numbers` (the ``ok`` ones)."""
        seeds = seeds_of(cell.sweep_at(self.scale), self.scale) or (None,)
        out = {}
        for seed in seeds:
            run = self.find(cell, seed)
            if isinstance(run, RunRecord) and run.status == "ok":
                out["" if seed is None else seed] = run.info
        return out

    def seed_numbers(self, cell: RunCell) -> dict[str, tuple[float, ...]] | Missing:
        """``{seed: numbers}`` over the seeds of ``cell``'s sweep that finished (``{"": numbers}``
        at scales that run each cell once); Missing (the first seed's reason) if none did."""
        seeds = seeds_of(cell.sweep_at(self.scale), self.scale)
        if not seeds:
            got = self.numbers(cell)
            return got if isinstance(got, Missing) else {"": got}
        out: dict[str, tuple[float, ...]] = {}
        first: Missing | None = None
        for seed in seeds:
            got = self.numbers(cell, seed)
            if isinstance(got, Missing):
                first = first or Missing(f"seed {seed}: {got.reason}")
            else:
                out[seed] = got
        return out if out else first  # type: ignore[return-value]

    def value(self, cell: Cell) -> str | Missing:
        """The formatted value of ``cell`` (``mean ± std`` over seeds where runs repeat), or why
        it is missing."""
        if isinstance(cell, BenchCell):
            return self._bench(cell)
        got = self.seed_numbers(cell)
        if isinstance(got, Missing):
            return got
        first = self.find(cell, next(iter(got)) or None)
        # A run of no sweep config: its settings are its own, not necessarily the scale's.
        plain = " (a run outside the sweeps)" if getattr(first, "identity", None) else ""
        return format_seeds(got, seeds_of(cell.sweep_at(self.scale), self.scale)) + plain

    def bench(self, sweep: str) -> dict | Missing:
        path = self.root / sweep / "benchmark.json"
        if not path.is_file():
            return Missing(f"benchmark not run: {self._rel(path)} does not exist")
        try:
            data = json.loads(path.read_text())
            if not isinstance(data, dict):
                raise ValueError("expected a JSON object")
        except ValueError as exc:
            return Missing(f"{self._rel(path)} is not valid JSON ({exc})")
        if data.get("status") != "ok":
            error = _summary(data.get("error")) or "no error message"
            return Missing(f"benchmark failed: {error} ({self._rel(path)})")
        return data

    def _bench(self, cell: BenchCell) -> str | Missing:
        data = self.bench(cell.sweep)
        if isinstance(data, Missing):
            return data
        value = (data.get("iters_per_s") or {}).get(str(cell.n_frames))
        if not isinstance(value, int | float):
            return Missing(f"benchmark has no speed for {cell.n_frames} frames "
                           f"({self._rel(self.root / cell.sweep / 'benchmark.json')})")
        return f"{float(value):.3g}"


def trunk_weights(trunk: str) -> str:
    """The ``model.weights`` of config group choice ``trunk=<trunk>`` (``scratch`` -> ``none``);
    raises ValueError naming the choices for an unknown one."""
    from robustloc.training.configs import CONFIG_DIR

    folder = Path(CONFIG_DIR) / "trunk"
    path = folder / f"{trunk}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in folder.glob("*.yaml")))
        raise ValueError(f"trunk {trunk!r}: expected one of {known}")
    return str((yaml.safe_load(path.read_text()) or {}).get("weights"))


def _compose_choices(sweep_id: str) -> dict[str, str] | None:
    """The Hydra group choices of the training config with ``+sweep=<sweep_id>`` (the sweep
    configs of ``robustloc.paper.reproduce.EXPERIMENTS``), with its trunk weights under
    :data:`WEIGHTS_KEY`; None where they are not found."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException

    from robustloc.paper.reproduce import EXPERIMENTS
    from robustloc.training.configs import CONFIG_DIR

    if not (EXPERIMENTS / "sweep" / f"{sweep_id}.yaml").is_file():
        return None
    try:
        with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
            cfg = compose("config", overrides=[f"hydra.searchpath=[file://{EXPERIMENTS.resolve()}]",
                                               f"+sweep={sweep_id}"], return_hydra_config=True)
    except HydraException:
        return None
    out = {str(k): str(v) for k, v in cfg.hydra.runtime.choices.items()}
    weights = cfg.get("model", {}).get("weights")
    if weights is not None:
        out[WEIGHTS_KEY] = str(weights)
    return out


def format_seeds(got: Mapping[str, Sequence[float]], wanted: Sequence[str]) -> str:
    """A cell's text from its per-seed numbers: ``mean ± std`` per number (the numbers alone
    where runs do not repeat), and how many of the ``wanted`` seeds it has when not all."""
    if list(got) == [""]:
        return " / ".join(_fmt(v) for v in got[""])
    text = " / ".join(mean_std(values) for values in zip(*got.values(), strict=True))
    return text if len(got) == len(wanted) else f"{text} ({len(got)} of {len(wanted)} seeds)"


def _fmt(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else str(value)


def mean_std(values: Sequence[float]) -> str:
    """``"mean ± std"`` (sample standard deviation, n - 1) of the values, 2 decimals; one value
    is written alone."""
    if len(values) == 1:
        return _fmt(values[0])
    return f"{_fmt(statistics.mean(values))} ± {_fmt(statistics.stdev(values))}"


