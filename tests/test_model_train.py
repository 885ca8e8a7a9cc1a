"""SAL model training, checkpoints and inference (paper §3.4, App. A.2)."""
from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import pytest
import torch

from sal_lite.data import Frame, encode_labels, write_frame
from sal_lite.lidar.pseudo_io import read_pseudo
from sal_lite.model import infer, train
from sal_lite.model.data import Sample, compact_ids, gt_instances, load_samples
from sal_lite.model.infer import flatten_queries, load_checkpoint, load_model, predict_points
from sal_lite.model.network import SALModel
from sal_lite.model.presets import CLASSROOM, InferConfig, ModelConfig


pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY = replace(
    CLASSROOM, name="tiny",
    model=ModelConfig(voxel_size=0.5, channels=(8, 16), blocks=1, d_model=32, heads=2,
                      num_queries=12, num_layers=1, ffn_dim=64),
    train=replace(CLASSROOM.train, epochs=2, lr_drop=100, lr=1e-3, batch_size=1, loss_points=1024,
                  rot=False, flip=False, scale=(1.0, 1.0), translate=0.0))


def _scene(seed: int, k: int = 5, per: int = 300):
    """k car blobs (GT things) on a road plane (GT stuff); returns points (N, 4), SemanticKITTI labels."""
    rng = np.random.default_rng(seed)
    pts, sem, inst = [], [], []
    for i in range(k):
        c = np.array([*rng.uniform(-12, 12, 2), -1.0])
        pts.append(c + rng.normal(0, 0.6, (per, 3)))
        sem.append(np.full(per, 10))
        inst.append(np.full(per, i + 1))
    ground = np.c_[rng.uniform(-15, 15, (per * 2, 2)), np.full(per * 2, -2.0)]
    pts.append(ground)
    sem.append(np.full(len(ground), 40))
    inst.append(np.zeros(len(ground), int))
    xyz = np.concatenate(pts)
    points = np.c_[xyz, rng.random(len(xyz))].astype(np.float32)
    return points, encode_labels(np.concatenate(sem), np.concatenate(inst))


def _sample(seed: int, token_dim: int = 8) -> Sample:
    points, labels = _scene(seed)
    inst = gt_instances(labels)
    tok = np.random.default_rng(seed).normal(size=(int(inst.max()), token_dim)).astype(np.float32)
    return Sample(points, inst, tok / np.linalg.norm(tok, axis=1, keepdims=True), f"{seed:06d}", False)


def test_gt_instances_things_by_instance_stuff_by_class():
    sem = np.array([10, 10, 10, 40, 40, 0, 48])
    inst = np.array([1, 1, 2, 0, 7, 0, 3])
    ids = gt_instances(encode_labels(sem, inst))
    assert ids[0] == ids[1] != ids[2]            # two cars
    assert ids[3] == ids[4]                      # road: one segment whatever the instance id
    assert ids[5] == 0 and ids[6] not in (ids[0], ids[2], ids[3])
    assert sorted(set(ids[ids > 0].tolist())) == [1, 2, 3, 4]


def test_tiny_model_overfits_one_scan(tmp_path):
    """60 steps on one scan (3 epochs of the scan repeated 20×): the total loss falls by at
    least 4× (measured ≈ 10×)."""
    p = replace(TINY, train=replace(TINY.train, epochs=3, lr=3e-3))
    rows = train.train(p, [_sample(0)] * 20, tmp_path / "ck.pt", progress=False)
    first, last = np.mean([r["loss"] for r in rows[:3]]), np.mean([r["loss"] for r in rows[-3:]])
    assert first / last > 4.0, (first, last)
    assert rows[-1]["dice"] < 0.5 * rows[0]["dice"] and rows[-1]["token"] < 0.5 * rows[0]["token"]


def test_training_is_deterministic_and_resumes(tmp_path):
    a = train.train(TINY, [_sample(1)], tmp_path / "a.pt", progress=False)
    b = train.train(TINY, [_sample(1)], tmp_path / "b.pt", progress=False)
    assert [r["loss"] for r in a] == [r["loss"] for r in b]
    p3 = replace(TINY, train=replace(TINY.train, epochs=3))
    c = train.train(p3, [_sample(1)], tmp_path / "a.pt", resume=True, progress=False)
    assert len(c) == 3 and c[:2] == a                # epochs 0-1 kept, epoch 2 trained
    assert load_checkpoint(tmp_path / "a.pt")["epoch"] == 3


def _with_train_keys(src, dst, **keys):
    """Copy of the checkpoint ``src`` at ``dst`` whose stored train settings have ``keys`` added."""
    ck = torch.load(src, weights_only=True)
    ck["preset"]["train"].update(keys)
    torch.save(ck, dst)
    return dst


def test_checkpoint_with_removed_options_off_loads_and_resumes_one_switched_on_is_named(tmp_path):
    """Training options removed after the tag pre-cleanup (presets.REMOVED_TRAIN): a checkpoint that
    stores them at their "off" values (every checkpoint written before) loads and resumes as without
    them; one trained with such an option on is one line naming the file, the option and the tag."""
    from sal_lite.model.presets import REMOVED_AT, REMOVED_TRAIN
    one = replace(TINY, train=replace(TINY.train, epochs=1))
    train.train(one, [_sample(3)], tmp_path / "new.pt", progress=False)
    old = _with_train_keys(tmp_path / "new.pt", tmp_path / "old.pt", **REMOVED_TRAIN)
    (tmp_path / "old.log.json").write_bytes((tmp_path / "new.log.json").read_bytes())
    assert load_model(old)[1] == one
    two = replace(one, train=replace(one.train, epochs=2))
    train.check_resume(old, two)                                       # nothing differs
    a = train.train(two, [_sample(3)], old, resume=True, progress=False)
    b = train.train(two, [_sample(3)], tmp_path / "new.pt", resume=True, progress=False)
    assert [r["loss"] for r in a] == [r["loss"] for r in b] and len(a) == 2
    on = _with_train_keys(tmp_path / "new.pt", tmp_path / "ema.pt", ema=0.995)
    with pytest.raises(ValueError, match=rf"ema\.pt: trained with train\.ema = 0\.995, .*{REMOVED_AT}") as e:
        load_model(on)
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match=r"train\.ema = 0\.995"):
        train.check_resume(on, two)
    unknown = _with_train_keys(tmp_path / "new.pt", tmp_path / "u.pt", no_such_option=1)
    with pytest.raises(ValueError, match=r"u\.pt: expected a SAL model checkpoint with settings this version reads"):
        load_model(unknown)                                            # an unknown setting is still refused


def test_checkpoint_from_other_preset_or_token_size_is_refused(tmp_path):
    train.train(replace(TINY, train=replace(TINY.train, epochs=1)), [_sample(2)], tmp_path / "ck.pt", progress=False)
    with pytest.raises(ValueError, match=r"preset 'tiny' with token_dim 8.*'classroom'"):
        load_model(tmp_path / "ck.pt", preset="classroom")
    with pytest.raises(ValueError, match=r"token_dim 8.*token_dim 512"):
        load_model(tmp_path / "ck.pt", token_dim=512)


def test_inference_uses_the_checkpoints_own_thresholds(tmp_path):
    """A checkpoint whose preset says obj_threshold = 1.01 (no query can pass) predicts no
    segment through load_model + predict_points, while an explicit InferConfig still overrides."""
    extreme = replace(TINY, infer=InferConfig(obj_threshold=1.01, overlap_threshold=0.0))
    train.train(replace(extreme, train=replace(TINY.train, epochs=1)), [_sample(2)], tmp_path / "ck.pt",
                progress=False)
    model, preset = load_model(tmp_path / "ck.pt")
    assert preset.infer.obj_threshold == 1.01 and model.infer_cfg == preset.infer
    points = _scene(2)[0]
    inst, tok = predict_points(model, points)
    assert inst.max() == 0 and len(tok) == 0                   # the checkpoint's 1.01 was used
    inst_all, _ = predict_points(model, points, InferConfig(0.0, 0.0))
    assert inst_all.max() > 0                                   # ... and an override still works


def test_empty_scan_gives_empty_prediction():
    model = SALModel(TINY.model, 8)
    inst, tok = predict_points(model, np.zeros((0, 4), np.float32))
    assert inst.shape == (0,) and tok.shape == (0, 8)


def test_flatten_queries_argmax_threshold_and_overlap_filter():
    obj = torch.tensor([3.0, 3.0, -3.0, 3.0])             # query 2 below the objectness cut
    big = 6.0
    masks = torch.tensor([[big, big, big, -big, -big, -big],
                          [-big, -big, big, big, -big, -big],   # overlaps query 0 at voxel 2
                          [big, big, big, big, big, big],
                          [-big, -big, -big, -big, -big, -big]])  # empty mask: dropped
    ids, kept = flatten_queries(obj, masks, InferConfig(0.5, 0.0))
    assert kept.tolist() == [0, 1] and ids.tolist()[:4] in ([1, 1, 1, 2], [1, 1, 2, 2]) and ids[4:].tolist() == [0, 0]
    masks[1, 2] = big + 1                                  # query 1 now wins voxel 2 ...
    ids, kept = flatten_queries(obj, masks, InferConfig(0.5, 0.9))
    assert kept.tolist() == [1] and ids.tolist() == [0, 0, 1, 1, 0, 0]   # ... query 0 keeps 2/3 < 0.9


def test_train_and_predict_commands_on_a_gt_sequence(tmp_path, monkeypatch):
    seq = tmp_path / "sequences" / "00"
    for i in range(2):
        points, labels = _scene(10 + i)
        write_frame(seq, Frame(points, labels, scan_id=f"{i:06d}"))
    assert len(load_samples(tmp_path, "gt")) == 2
    monkeypatch.setattr(train, "get_preset", lambda name: replace(TINY, name=name))
    p = argparse.ArgumentParser()
    train.add_arguments(p)
    ck = tmp_path / "run" / "sal.pt"
    assert train.run(p.parse_args(["--data", str(tmp_path), "--labels", "gt", "--out", str(ck), "--epochs", "1"])) == 0
    assert ck.with_suffix(".log.csv").read_text().count("\n") == 3     # header + 2 steps
    q = argparse.ArgumentParser()
    infer.add_arguments(q)
    monkeypatch.chdir(tmp_path / "run")                    # the default --out is relative: out/predict
    assert infer.run(q.parse_args(["--ckpt", str(ck), "--data", str(seq), "--obj-threshold", "0.0"])) == 0
    assert not (seq / "predictions_sal").exists()          # nothing written into the input dataset
    pred = tmp_path / "run" / "out" / "predict" / "sequences" / "00" / "pseudo" / "000001.npz"
    inst, tok, settings = read_pseudo(pred, n_points=len(_scene(11)[0]))
    assert tok.shape == (int(inst.max()), 0) and settings["preset"] == "classroom"
    again = load_samples(tmp_path, "pseudo", labels_root=tmp_path / "run" / "out" / "predict")   # pseudo layout
    assert [s.scan_id for s in again] == ["000000", "000001"] and np.array_equal(again[1].instance, inst)
    before = pred.read_bytes()                             # a rerun into its own --out is fine
    assert infer.run(q.parse_args(["--ckpt", str(ck), "--data", str(seq), "--obj-threshold", "0.0"])) == 0
    assert pred.read_bytes() == before
    with pytest.raises(FileExistsError, match=r"--out .*sequences/00: expected an empty or new folder, found "
                                              r"4 files \(labels/000000\.label, .*; --overwrite"):
        infer.run(q.parse_args(["--ckpt", str(ck), "--data", str(seq), "--out", str(seq)]))   # a dataset
    assert not (seq / "sequences").exists()


def test_pseudo_label_training_with_frankenfrustum_predicts_unit_tokens(tmp_path):
    """Pseudo-labels (frustum only, tokens D = 8) -> train with FrankenFrustum (+mix) -> the
    checkpoint's token head has D = 8 and predictions carry one unit token per instance."""
    from sal_lite.lidar.pseudo_io import write_pseudo
    seq = tmp_path / "sequences" / "00"
    rng = np.random.default_rng(0)
    for i in range(2):
        points, labels = _scene(30 + i)
        write_frame(seq, Frame(points, labels, scan_id=f"{i:06d}"))
        inst = gt_instances(labels)
        inst[~((points[:, 0] > 0) & (np.abs(points[:, 1]) < points[:, 0]))] = 0   # 90° "camera frustum"
        inst = compact_ids(inst, None)[0]
        write_pseudo(seq / "pseudo" / f"{i:06d}.npz", inst, rng.normal(size=(int(inst.max()), 8)), {"test": 1})
    samples = load_samples(tmp_path, "pseudo")
    assert all(s.partial and s.tokens.shape[1] == 8 for s in samples)
    p = replace(TINY, train=replace(TINY.train, epochs=1, franken_p=1.0, franken_mix_p=0.5))
    rows = train.train(p, samples, tmp_path / "ck.pt", progress=False)
    assert rows[-1]["token"] > 0 and rows[-1]["token_aux"] > 0
    model, _ = load_model(tmp_path / "ck.pt", token_dim=8)
    inst, tok = predict_points(model, samples[0].points, InferConfig(0.0, 0.0))
    assert int(inst.max()) > 0 and tok.shape == (int(inst.max()), 8) and np.allclose(np.linalg.norm(tok, axis=1), 1, atol=1e-5)


def test_resume_refuses_changed_hyper_parameters_unless_forced(tmp_path):
    """--resume continues only the run it was given (more epochs are fine); a changed lr is
    named in the refusal, and --force accepts it."""
    from sal_lite.errors import UserError
    ck = tmp_path / "r.pt"
    one = replace(TINY, train=replace(TINY.train, epochs=1))
    train.train(one, [_sample(3)], ck, progress=False)
    train.check_resume(ck, replace(one, train=replace(one.train, epochs=5)))       # more epochs: ok
    fast = replace(one, train=replace(one.train, lr=0.5, epochs=2))
    assert train.resume_differences(load_checkpoint(ck)["preset"], fast) == ["train.lr: 0.001 -> 0.5"]
    with pytest.raises(UserError, match=r"r\.pt: .*train\.lr: 0\.001 -> 0\.5.*--force"):
        train.train(fast, [_sample(3)], ck, resume=True, progress=False)
    rows = train.train(fast, [_sample(3)], ck, resume=True, progress=False, force=True)
    assert len(rows) == 2 and rows[-1]["lr"] == 0.5 and load_checkpoint(ck)["preset"]["train"]["lr"] == 0.5


def test_train_cli_guards_an_existing_checkpoint(tmp_path):
    ck = tmp_path / "c.pt"
    train.check_out(ck, resume=False, overwrite=False)                  # new path: fine
    ck.write_bytes(b"x")
    with pytest.raises(FileExistsError, match=r"c\.pt: expected a new checkpoint path.*--overwrite"):
        train.check_out(ck, resume=False, overwrite=False)
    train.check_out(ck, resume=True, overwrite=False)
    train.check_out(ck, resume=False, overwrite=True)
    with pytest.raises(IsADirectoryError, match="expected a file path"):
        train.check_out(tmp_path, resume=False, overwrite=True)


def test_lazy_training_masks_give_the_full_mask_loss_and_gradients():
    """In training the heads return mask embeddings and the loss takes the logits at its sampled points
    only; the loss and the gradients equal those of the full (Q, V) masks to float rounding."""
    from sal_lite.model.decoder import mask_logits
    from sal_lite.model.losses import scan_loss
    torch.manual_seed(0)
    g = np.random.default_rng(0)
    pts = np.concatenate([g.uniform(-15, 15, (2500, 3)), g.uniform(0, 1, (2500, 1))], 1).astype(np.float32)
    inst = torch.from_numpy((np.floor((pts[:, 0] + 15) / 5) + 1).astype(np.int64))     # 6 slabs of 5 m
    tok = torch.nn.functional.normalize(torch.randn(int(inst.max()), 8), dim=1)
    model = SALModel(replace(CLASSROOM.model, num_queries=20), 8).train()
    out = model([torch.from_numpy(pts)])[0]
    assert "masks" not in out["preds"][0] and "mask_embed" in out["preds"][0]
    full = dict(out, preds=[{k: v for k, v in p.items() if k not in ("mask_embed", "mask_feats")}
                            | {"masks": mask_logits(p)} for p in out["preds"]])
    w = CLASSROOM.train.loss_weights
    lazy_loss = scan_loss(out, inst, tok, w, 1000, torch.Generator().manual_seed(1))[0]
    full_loss = scan_loss(full, inst, tok, w, 1000, torch.Generator().manual_seed(1))[0]
    params = [p for p in model.parameters() if p.requires_grad]
    ga = torch.autograd.grad(lazy_loss, params, retain_graph=True, allow_unused=True)
    gb = torch.autograd.grad(full_loss, params, allow_unused=True)
    assert float(lazy_loss.detach()) > 0 and torch.allclose(lazy_loss, full_loss, rtol=1e-6)
    for a, b in zip(ga, gb):                 # per parameter, relative to its gradient's norm
        assert (a is None) == (b is None)
        if a is not None:
            assert float((a - b).norm()) <= 1e-4 * float(b.norm()) + 1e-7


def test_ctrl_c_during_a_save_leaves_the_checkpoint_and_its_logs_together(tmp_path, monkeypatch):
    """A SIGINT that arrives while epoch 2's checkpoint is written is held until its logs are
    written too, then stops the run (KeyboardInterrupt): checkpoint epoch 2, logs of 2 epochs,
    no temp files; the CLI reports it as one 'interrupted:' line naming the epoch, exit 130."""
    import json
    import os
    import signal

    from sal_lite.utils import atomic_write
    calls = []

    def write_and_interrupt(path, write):
        calls.append(path)
        if len(calls) == 4:                          # epoch 2's checkpoint (ckpt, json, csv per save)
            os.kill(os.getpid(), signal.SIGINT)
        return atomic_write(path, write)
    monkeypatch.setattr(train, "atomic_write", write_and_interrupt)
    out = tmp_path / "ck.pt"
    p3 = replace(TINY, train=replace(TINY.train, epochs=3))
    # Python's own SIGINT handling, whatever an earlier test of the session left (seen once in the full suite)
    old_handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    old_mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])
    try:
        with pytest.raises(KeyboardInterrupt):
            train.train(p3, [_sample(1)], out, progress=False)
    finally:
        signal.signal(signal.SIGINT, old_handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
    assert len(calls) == 6 and load_checkpoint(out)["epoch"] == 2
    csv_path, json_path = train.log_paths(out)
    assert {r["epoch"] for r in json.loads(json_path.read_text())} == {0, 1}
    assert csv_path.read_text().splitlines()[-1].startswith("1,")
    assert not [f for f in tmp_path.iterdir() if ".tmp" in f.name]
    assert train.interrupted_note(out) == f"{out} holds epoch 2 (the last finished one); rerun with --resume to continue"
    assert train.interrupted_note(tmp_path / "none.pt").startswith("no checkpoint written yet")


def test_train_command_reports_ctrl_c_in_one_line(tmp_path, monkeypatch, capsys):
    import os
    import signal
    import time

    from sal_lite import cli
    before = signal.getsignal(signal.SIGTERM)

    def stop(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(train, "train", stop)
    monkeypatch.setattr(train, "load_samples", lambda *a, **k: [_sample(1)])
    argv = ["train", "--data", str(tmp_path), "--labels", "gt", "--out", str(tmp_path / "t.pt")]
    assert cli.main(argv) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"interrupted: no checkpoint written yet ({tmp_path / 't.pt'}); rerun the same command to start again")

    def term(*a, **k):                               # SIGTERM: 143, and --overwrite's old file is named as such
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
    monkeypatch.setattr(train, "train", term)
    (tmp_path / "t.pt").write_bytes(b"an older checkpoint")
    assert cli.main([*argv, "--overwrite"]) == 143
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"interrupted: no checkpoint of this run written yet ({tmp_path / 't.pt'} is still the one --overwrite "
        f"replaces); rerun the same command to start again")
    assert signal.getsignal(signal.SIGTERM) is before and (tmp_path / "t.pt").read_bytes() == b"an older checkpoint"
