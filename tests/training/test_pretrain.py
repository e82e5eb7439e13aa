"""robustloc-pretrain: the corpus is disjoint from every built-in scene, pretraining is
deterministic and resumable, and model.weights=synthetic loads the trunk it writes (or says in
one line how to make it)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from filelock import FileLock

from robustloc.data.synthetic import corpus as corpus_module
from robustloc.data.synthetic.corpus import (
    CorpusSpec,
    check_disjoint,
    corpus_town,
    layout_fingerprint,
    load_corpus,
    render_corpus,
)
from robustloc.data.synthetic.renderer import LABELS
from robustloc.data.synthetic.scenes import plan_scene
from robustloc.models import ResNetBackbone
from robustloc.training import pretrain as pt

pytestmark = pytest.mark.usefixtures("one_thread")

TINY = pt.PretrainSpec("resnet18", towns=2, frames=4, image_size=32, steps=4, batch_size=2)


def test_corpus_towns_share_no_layout_with_a_builtin_scene(monkeypatch):
    spec = CorpusSpec(towns=3, frames=1)
    check_disjoint(spec)  # raises on a shared layout
    corpus = {layout_fingerprint(corpus_town(spec, k).town) for k in range(3)}
    assert len(corpus) == 3
    builtin = {layout_fingerprint(plan_scene(s, 0, procedural=True).town)
               for s in ("synth_loop", "synth_robotcar")}
    assert not corpus & builtin
    # The check can fail: a corpus whose town is synth_loop's is refused.
    loop = plan_scene("synth_loop", 0)
    assert layout_fingerprint(loop.town) in builtin
    monkeypatch.setattr(corpus_module, "corpus_town", lambda spec, k: loop)
    with pytest.raises(ValueError, match="corpus town 0 has the layout of synth_loop"):
        check_disjoint(spec)


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory, one_thread):
    """The trunk file of one TINY pretraining, its corpus rendered at the default place (the
    output folder), at the tests' one thread (the weights the same-seed test compares bit for
    bit); shared by the module's tests."""
    return pt.pretrain(tmp_path_factory.mktemp("pretrained"), TINY, progress=False,
                       log=lambda m: None)


@pytest.fixture(scope="module")
def corpus(pretrained):
    """The root of TINY's corpus, rendered once for the module (rendering is most of a tiny
    pretraining)."""
    return pretrained.parent


def test_corpus_files_hold_frames_and_labels(corpus):
    spec = TINY.corpus()
    folder = render_corpus(corpus, spec)
    assert folder.name == f"corpus-{spec.digest()}"
    data = load_corpus(corpus, spec)
    assert data["train"]["images"].shape == (4, 32, 43, 3)
    assert data["held_out"]["labels"].shape == (4, 32, 43)
    assert set(np.unique(data["train"]["labels"])) <= set(LABELS.values()) | {255}
    # Rendering again reuses the files (cached, resumable town by town).
    stamp = (folder / "town-0.npz").stat().st_mtime_ns
    render_corpus(corpus, spec)
    assert (folder / "town-0.npz").stat().st_mtime_ns == stamp


def _weights(path):
    return torch.load(path, map_location="cpu", weights_only=True)


def test_same_seed_same_weights_and_an_interrupted_run_resumes_to_them(tmp_path, monkeypatch,
                                                                      corpus, pretrained):
    b = pt.pretrain(tmp_path / "b", TINY, corpus, progress=False, log=lambda m: None)
    wa, wb = _weights(pretrained), _weights(b)
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    # Another seed gives other weights.
    other = pt.pretrain(tmp_path / "c", pt.PretrainSpec(**{**TINY.__dict__, "seed": 1}),
                        corpus, progress=False, log=lambda m: None)
    assert not all(torch.equal(wa[k], _weights(other)[k]) for k in wa
                   if wa[k].is_floating_point())
    # Killed after step 3 (its state saved at step 2), then run again: the same weights.
    real_batch = pt._batch

    def dies_at_step_3(images, labels, spec, step):
        if step == 3:
            raise KeyboardInterrupt
        return real_batch(images, labels, spec, step)

    monkeypatch.setattr(pt, "_batch", dies_at_step_3)
    with pytest.raises(KeyboardInterrupt):
        pt.pretrain(tmp_path / "d", TINY, corpus, save_every=2, progress=False,
                    log=lambda m: None)
    assert not (tmp_path / "d" / "synthetic-resnet18.pth").exists()
    monkeypatch.setattr(pt, "_batch", real_batch)
    said = []
    d = pt.pretrain(tmp_path / "d", TINY, corpus, save_every=2, progress=False,
                    log=said.append)
    assert any("resuming resnet18 at step 2/4" in m for m in said)
    wd = _weights(d)
    assert all(torch.equal(wa[k], wd[k]) for k in wa)
    record = json.loads(d.with_suffix(".json").read_text())
    assert record["digest"] == TINY.digest() and 0.0 <= record["held_out"]["miou"] <= 1.0
    assert {"miou", "pixel_accuracy"} <= set(record["majority_class_baseline"])


def test_weights_synthetic_loads_the_trunk_and_says_how_to_make_a_missing_one(tmp_path,
                                                                              monkeypatch,
                                                                              pretrained):
    path = pretrained
    monkeypatch.setenv("ROBUSTLOC_PRETRAINED_DIR", str(path.parent))
    trunk = ResNetBackbone("resnet18", "synthetic")
    saved = _weights(path)
    assert torch.equal(trunk.stages[0][0].weight, saved["conv1.weight"])
    assert torch.equal(trunk.stages[4][1].bn2.running_var, saved["layer4.1.bn2.running_var"])
    monkeypatch.setenv("ROBUSTLOC_PRETRAINED_DIR", str(tmp_path / "empty"))
    with pytest.raises(FileNotFoundError, match="robustloc-pretrain --backbone resnet34") as err:
        ResNetBackbone("resnet34", "synthetic")
    assert "\n" not in str(err.value)


def test_pretrained_recipe_is_not_replaced_silently(corpus, pretrained):
    said = []
    pt.pretrain(pretrained.parent, TINY, corpus, progress=False, log=said.append)
    assert any("up to date" in m for m in said)
    with pytest.raises(ValueError, match="another recipe"):
        pt.pretrain(pretrained.parent, pt.PretrainSpec(**{**TINY.__dict__, "steps": 5}), corpus,
                    progress=False, log=lambda m: None)


def test_console_script_exit_status(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "robustloc.training.pretrain", "--out",
                          str(tmp_path), "--steps", "0", "--no-progress"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        "robustloc-pretrain: error: --steps and --batch-size must be >= 1, got 0, 32"]


def test_a_second_pretraining_of_the_same_trunk_is_refused_with_one_line(tmp_path, capsys):
    out = tmp_path / "trunks"
    out.mkdir()
    with FileLock(out / ".pretrain-resnet18.lock", timeout=0):
        with pytest.raises(pt.PretrainLockedError) as err:
            pt.pretrain(out, TINY, tmp_path / "corpus", progress=False, log=lambda m: None)
        status = pt.main(["--out", str(out), "--steps", "4", "--no-progress"])
    assert "another robustloc-pretrain is training the resnet18 trunk" in str(err.value)
    lines = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and "another robustloc-pretrain" in lines[0]
    # Nothing was rendered or trained meanwhile, and the lock is free again afterwards.
    assert sorted(p.name for p in out.iterdir()) == [".pretrain-resnet18.lock"]
    assert not (tmp_path / "corpus").exists()
