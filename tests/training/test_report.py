"""robustloc-report: the run page in a real headless Chromium (offline), the sweep page, bad
input. The run folder is a fixture (a tiny prepared scene, TUM files with known errors,
results.json scored by PoseErrors), not a training run."""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from robustloc.training.report import REPORT_NAME, WORST, load_run, write_report
from robustloc.training.report_cli import WORST as CLI_WORST
from robustloc.training.report_cli import main
from robustloc.training.summary import format_run_summary
from tests.helpers import REPORT_SEQUENCES as TEST_SEQUENCES
from tests.helpers import write_report_run, write_tiny_scene

FRAMES = 40


@pytest.fixture(scope="module")
def report_run(tmp_path_factory) -> tuple[Path, dict]:
    base = tmp_path_factory.mktemp("report")
    root = write_tiny_scene(base / "data", frames=FRAMES)
    run_dir = base / "run"
    results = write_report_run(root, run_dir)
    write_report(run_dir)
    return run_dir, results


def _chromium() -> str:
    path = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome"))
                 if p), None)
    if path is None:
        pytest.skip("no Chromium on this machine (Debian: apt-get install chromium); the report "
                    "page is not checked in a browser")
    return path


@pytest.mark.slow  # a browser start-up and page load, end to end
def test_report_page_in_headless_chromium(report_run, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright not installed")
    run_dir, results = report_run
    page_path = run_dir / REPORT_NAME
    problems, requests = [], []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=_chromium(), args=["--no-sandbox"])
        context = browser.new_context(offline=True, viewport={"width": 1280, "height": 1000})
        page = context.new_page()
        # A 5 MB page on a loaded machine can take longer than playwright's default 30 s.
        page.set_default_timeout(300_000)
        page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: problems.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto(page_path.as_uri())
        page.wait_for_function("document.querySelectorAll('#trajectory .point').length > 0")
        points = page.evaluate("document.querySelectorAll('#trajectory .scatterlayer .point')"
                               ".length")
        plotted = page.evaluate("""Array.from(document.getElementById('trajectory')._fullData)
            .filter(t => t.meta === 'estimate')
            .flatMap(t => Array.from({length: t._length}, (_, i) => t.customdata[i][3]))""")
        cells = page.evaluate("""Array.from(document.querySelectorAll('#errors td[data-key]'))
            .map(td => [td.dataset.key, td.dataset.value, td.textContent])""")
        # Hover an estimate: the frame's thumbnail appears.
        box = page.locator("#trajectory .scatterlayer .point").nth(7).bounding_box()
        page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        page.wait_for_function("document.querySelector('#hover').style.display === 'block'")
        thumbnail = page.evaluate("document.querySelector('#hover img').src")
        hover_text = page.evaluate("document.querySelector('.hoverlayer').textContent")
        shot = tmp_path / "report_page.png"
        page.screenshot(path=str(shot))
        browser.close()

    assert problems == []
    assert [u for u in requests if not u.startswith(("file:", "data:"))] == []
    assert points == FRAMES * len(TEST_SEQUENCES)
    # The plotted per-frame errors are those results.json was scored from.
    assert np.mean(plotted) == pytest.approx(results["test"]["t_mean"], rel=1e-12)
    assert np.median(plotted) == pytest.approx(results["test"]["t_median"], rel=1e-12)
    # Every number of results.json's test and baseline is in the table, exactly.
    expected = {f"{seq}/{k}": v for seq, m in
                {**results["test_per_sequence"], "all": results["test"]}.items()
                for k, v in m.items()}
    expected |= {f"baseline:{seq}/{k}": v for seq, m in results["baseline"].items()
                 for k, v in m.items() if k in ("t_mean", "t_median", "r_mean", "r_median")}
    shown = {key: float(value) for key, value, _ in cells}
    assert shown == expected
    assert all(f"{float(value):.4g}" == text for _, value, text in cells)
    assert thumbnail.startswith("data:image/jpeg;base64,")
    assert "translation error" in hover_text and "timestamp" in hover_text
    pixels = np.asarray(Image.open(shot).convert("RGB"), dtype=np.float64)
    assert pixels.std() > 20 and len(np.unique(pixels.reshape(-1, 3), axis=0)) > 100
    if os.environ.get("ROBUSTLOC_REPORT_SCREENSHOT"):
        shutil.copyfile(shot, os.environ["ROBUSTLOC_REPORT_SCREENSHOT"])


def test_run_page_holds_the_frames_and_config(report_run):
    run_dir, results = report_run
    run = load_run(run_dir)
    assert [s.name for s in run.sequences] == list(TEST_SEQUENCES)
    assert all(s.images is not None and len(s.images) == FRAMES for s in run.sequences)
    text = (run_dir / REPORT_NAME).read_text()
    assert text.count("<figure>") == 20
    assert "scene: synth_loop" in text
    summary = format_run_summary(results)
    assert f"report page:     {run_dir / REPORT_NAME}" in summary


def test_run_page_without_the_images(tmp_path, report_run):
    run_dir, _ = report_run
    moved = tmp_path / "run"
    shutil.copytree(run_dir, moved)
    config = yaml.safe_load((moved / "config.yaml").read_text())
    config["data"]["root"] = str(tmp_path / "absent")
    (moved / "config.yaml").write_text(yaml.safe_dump(config))
    write_report(moved)
    text = (moved / REPORT_NAME).read_text()
    assert text.count("image not found") == 20


def test_sweep_page_links_every_run(tmp_path, report_run):
    run_dir, _ = report_run
    sweep = tmp_path / "sweep"
    for k in range(2):
        shutil.copytree(run_dir, sweep / f"{k}")
        results = json.loads((sweep / f"{k}" / "results.json").read_text())
        results["overrides"] = [f"seed={k}", "graph=grid"]
        (sweep / f"{k}" / "results.json").write_text(json.dumps(results))
        (sweep / f"{k}" / REPORT_NAME).unlink()
    assert main([str(sweep)]) == 0
    text = (sweep / REPORT_NAME).read_text()
    for k in range(2):
        assert (sweep / f"{k}" / REPORT_NAME).is_file()
        assert f'href="{k}/{REPORT_NAME}"' in text
    # Only the varied override gets a column.
    assert "<th>seed</th>" in text and "<th>graph</th>" not in text


def test_a_folder_without_runs_is_one_line(tmp_path, capsys):
    assert CLI_WORST == WORST
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no results.json" in err and str(tmp_path) in err


def test_worst_frames_with_salience_maps_of_the_runs_checkpoint(tmp_path, report_run):
    from tests.inference.test_inference import net, save_checkpoint

    run_dir, _ = report_run
    moved = tmp_path / "run"
    shutil.copytree(run_dir, moved)
    save_checkpoint(moved / "checkpoints" / "best.ckpt", net())
    config = yaml.safe_load((moved / "config.yaml").read_text())
    config["model"] = {"_target_": "robustloc.models.RobustLoc", "backbone": "resnet18"}
    config["data"].update({"n_frames": 3, "skip": 1, "image_size": 32})
    (moved / "config.yaml").write_text(yaml.safe_dump(config))
    results = json.loads((moved / "results.json").read_text())
    results["best_ckpt"] = str(moved / "checkpoints" / "best.ckpt")
    (moved / "results.json").write_text(json.dumps(results))
    assert main([str(moved), "--worst", "3", "--salience"]) == 0
    text = (moved / REPORT_NAME).read_text()
    assert text.count("<figure>") == 3
    overlays = re.findall(r'class="salience" src="data:image/png;base64,([^"]+)"', text)
    assert len(overlays) == 3
    for data in overlays:
        # The 32 px frame beside its heat map.
        image = Image.open(io.BytesIO(base64.b64decode(data)))
        assert image.size == (64, 32)
