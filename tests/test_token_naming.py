"""sal_lite.prompt.naming (the token benchmark) and sal_lite.model.token_refit (the head refit), on
hand-made scans whose right answers are known, with the real shipped LiteCLIP text encoder."""
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from sal_lite.data.labels import encode_labels, from_learning
from sal_lite.prompt.naming import class_accuracy, oov_accuracy, token_naming
from sal_lite.prompt.zeroshot import classify_tokens
from sal_lite.tokens import get_encoder
from sal_lite.tokens.zeroshot import prompt_embeddings


@pytest.fixture(scope="module")
def enc():
    return get_encoder()


def _frame(learning_ids, inst, names=None):
    """A scan of 100-point segments: GT learning class and instance id per segment."""
    sem = from_learning(np.repeat(learning_ids, 100))
    labels = encode_labels(sem, np.repeat(inst, 100))
    meta = {"instances": {str(i): {"name": n} for i, n in (names or {}).items()}}
    f = SimpleNamespace(labels=labels, meta=meta, scan_id="x")
    f.sem, f.inst = labels & 0xFFFF, labels >> 16
    return f


def _text(enc, prompt):
    return prompt_embeddings(enc, [f"a photo of a {prompt}."])[0]


def test_accuracy_counts_what_the_text_encoder_says(enc):
    # learning ids 1 car, 9 road, 13 building: tokens = the text embedding of each class name
    frame = _frame([1, 9, 13], [1, 0, 0])
    ids = np.repeat([1, 2, 3], 100)
    right = np.stack([_text(enc, w) for w in ("car", "road", "building")])
    k = classify_tokens(right, "semantic_kitti", enc)[0]
    assert list(k) == [0, 8, 12]                          # the encoder names its own text embeddings
    r = token_naming([(ids, right)], [(ids, right)], [frame], encoder=enc)
    assert r["n_matched"] == 3 and r["student"]["macro"] == 1.0 and r["ratio"] == 1.0
    collapsed = np.repeat(right[:1], 3, 0)                # every segment gets the car token
    r = token_naming([(ids, collapsed)], [(ids, right)], [frame], encoder=enc)
    assert r["student"]["per_class"] == {"car": 1.0, "road": 0.0, "building": 0.0}
    assert r["student"]["macro"] == pytest.approx(1 / 3) and r["ratio"] == pytest.approx(1 / 3)
    assert r["agreement"]["spread_pred"] == pytest.approx(1.0, abs=1e-5)


def test_only_matched_segments_in_the_mask_count(enc):
    frame = _frame([1, 9], [1, 0])
    tok = np.stack([_text(enc, "car"), _text(enc, "road")])
    pred = np.repeat([1, 0], 100)                         # the road is not predicted
    teacher = np.repeat([1, 2], 100)
    r = token_naming([(pred, tok[:1])], [(teacher, tok)], [frame], encoder=enc)
    assert r["n_matched"] == 1 and r["student"]["per_class"] == {"car": 1.0}
    mask = np.r_[np.zeros(100, bool), np.ones(100, bool)]  # only the road's points: nothing matched
    r = token_naming([(pred, tok[:1])], [(teacher, tok)], [frame], [mask], encoder=enc)
    assert r["n_matched"] == 0 and np.isnan(r["student"]["macro"])


def test_oov_accuracy_is_the_text_against_other(enc):
    tok = np.stack([_text(enc, "trash bin"), _text(enc, "other")])
    r = oov_accuracy(tok, np.array(["trash bin", "trash bin"]), enc)
    assert r["per_name"] == {"trash bin": (1, 2)} and r["all"] == 0.5
    assert np.isnan(oov_accuracy(tok, np.array(["", ""]), enc)["all"])


def test_class_accuracy_macro_is_per_class_mean(enc):
    car, road = _text(enc, "car"), _text(enc, "road")
    r = class_accuracy(np.stack([car, car, car, road]), np.array([1, 1, 1, 1]), enc)   # all GT cars
    assert r["per_class"] == {"car": 0.75} and r["instance"] == 0.75


def test_refit_fits_the_head_to_queries_and_keeps_the_rest(tmp_path, one_torch_thread):
    from sal_lite.model.data import Sample
    from sal_lite.model.infer import load_model, predict_points
    from sal_lite.model.network import SALModel
    from sal_lite.model.presets import CLASSROOM, replace
    from sal_lite.model.token_refit import collect_pairs, fit_head, refit_token_head
    # fit_head: queries that are a noisy one-hot code of 3 classes -> their class token
    rng = np.random.default_rng(0)
    cls = rng.integers(0, 3, 600)
    x = (np.eye(3, 16)[cls] + 0.1 * rng.normal(size=(600, 16))).astype(np.float32)
    targets = np.eye(3, 8)[cls].astype(np.float32)
    head = fit_head(x, targets, 16, steps=300, seed=0)
    y = torch.nn.functional.normalize(head(torch.from_numpy(x)), dim=1).detach().numpy()
    assert (y.argmax(1) == cls).mean() == 1.0 and (y * targets).sum(1).mean() > 0.95
    again = fit_head(x, targets, 16, steps=300, seed=0)
    assert all(torch.equal(a, b) for a, b in zip(head.state_dict().values(), again.state_dict().values()))
    # refit on a tiny random model: every weight but the token head's is kept, so are the segments
    preset = replace(CLASSROOM, model=replace(CLASSROOM.model, num_queries=8))
    model = SALModel(preset.model, 8)
    torch.manual_seed(0)
    ckpt = tmp_path / "m.pt"
    torch.save({"model": model.state_dict(), "preset": preset.to_dict(), "token_dim": 8, "epoch": 1}, ckpt)
    pts = np.c_[rng.uniform(-20, 20, (3000, 3)), rng.uniform(0, 1, 3000)].astype(np.float32)
    m, _ = load_model(ckpt)
    inst, _ = predict_points(m, pts)
    assert inst.max() >= 1
    label = inst.astype(np.int64)                         # labels = the model's own segments: all match
    tok = np.eye(int(label.max()), 8, dtype=np.float32)
    s = Sample(pts, label, tok)
    emb, t = collect_pairs(m, [s], min_points=1)
    assert len(emb) == len(np.unique(label[label > 0])) and emb.shape[1] == preset.model.d_model
    info = refit_token_head(ckpt, [s], tmp_path / "r.pt", steps=50, min_points=1, rotations=1, progress=False,
                            namer=0)
    assert info["pairs"] == len(emb)
    new = torch.load(tmp_path / "r.pt", weights_only=True)
    old = model.state_dict()
    assert all(torch.equal(old[k], new["model"][k]) for k in old)        # the paper's shared head too
    added = set(new["model"]) - set(old)
    assert added and all(k.startswith("decoder.final_token.") for k in added)
    assert new["preset"]["model"]["final_token_head"] and not preset.model.final_token_head
    m2, _ = load_model(tmp_path / "r.pt")
    inst2, tok2 = predict_points(m2, pts)
    assert np.array_equal(inst2, inst) and not np.allclose(tok2, predict_points(m, pts)[1])
    paper, _ = load_model(tmp_path / "r.pt", token_head="shared")         # the paper's tokens again
    assert np.array_equal(predict_points(paper, pts)[1], predict_points(m, pts)[1])
    with pytest.raises(ValueError, match="token_head"):
        load_model(tmp_path / "r.pt", token_head="aux")


def test_final_token_head_gives_the_last_layers_tokens_only(tmp_path, one_torch_thread):
    from sal_lite.model.infer import load_model, predict_segments
    from sal_lite.model.network import SALModel
    from sal_lite.model.presets import CLASSROOM, replace
    from sal_lite.model.token_refit import refit_token_head
    from sal_lite.model.data import Sample
    cfg = replace(CLASSROOM.model, num_queries=8, final_token_head=True)
    torch.manual_seed(0)
    model = SALModel(cfg, 8)
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-20, 20, (3000, 3)), rng.uniform(0, 1, 3000)].astype(np.float32)
    model.train()
    preds = model([torch.from_numpy(pts)])[0]["preds"]
    shared = lambda p: torch.nn.functional.normalize(model.decoder.heads.token(p["embed"]), dim=-1)
    own = lambda p: torch.nn.functional.normalize(model.decoder.final_token(p["embed"]), dim=-1)
    assert all(torch.allclose(p["tokens"], shared(p)) for p in preds[:-1])      # deep supervision: shared head
    assert torch.allclose(preds[-1]["tokens"], own(preds[-1]))
    assert not torch.allclose(preds[-1]["tokens"], shared(preds[-1]), atol=1e-3)
    # inference (final_only) reads the same head as the eval path's last layer
    model.eval()
    with torch.no_grad():
        full = model([torch.from_numpy(pts)])[0]["preds"][-1]["tokens"]
        fast = model([torch.from_numpy(pts)], final_only=True)[0]["preds"][-1]["tokens"]
    assert torch.allclose(full, fast, atol=1e-5)
    # the refit replaces the final head, nothing else
    preset = replace(CLASSROOM, model=cfg)
    ckpt = tmp_path / "m.pt"
    torch.save({"model": model.state_dict(), "preset": preset.to_dict(), "token_dim": 8, "epoch": 1}, ckpt)
    m, _ = load_model(ckpt)
    inst, _, _ = predict_segments(m, pts)
    assert inst.max() >= 1
    s = Sample(pts, inst.astype(np.int64), np.eye(int(inst.max()), 8, dtype=np.float32))
    refit_token_head(ckpt, [s], tmp_path / "r.pt", steps=20, min_points=1, rotations=1, progress=False, namer=0)
    new, old = torch.load(tmp_path / "r.pt", weights_only=True)["model"], model.state_dict()
    changed = {k for k in old if not torch.equal(old[k], new[k])}
    assert changed and all(k.startswith("decoder.final_token.") for k in changed) and set(new) == set(old)



def _shapes(rng, n, kind):
    """n segments of 200 points at random azimuths and ranges: kind 0 a vertical pole (0.2 m wide, 3 m
    tall), kind 1 a flat ground patch (3 x 3 m)."""
    out = []
    for _ in range(n):
        az, r = rng.uniform(-np.pi, np.pi), rng.uniform(5, 30)
        c = np.array([r * np.cos(az), r * np.sin(az), -1.7])
        if kind == 0:
            d = np.c_[rng.uniform(-0.1, 0.1, (200, 2)), rng.uniform(0, 3, 200)]
        else:
            d = np.c_[rng.uniform(-1.5, 1.5, (200, 2)), rng.normal(0, 0.02, 200)]
        out.append(np.c_[c + d, rng.uniform(0, 1, 200)].astype(np.float32))
    return out


def test_segment_sets_do_not_depend_on_azimuth_and_the_namer_learns_shapes(one_torch_thread):
    from sal_lite.model.augment import rotate_z
    from sal_lite.model.namer import fit_namer, segment_sets
    rng = np.random.default_rng(0)
    segs = _shapes(rng, 3, 0) + _shapes(rng, 3, 1)
    pts = np.concatenate(segs)
    inst = np.repeat(np.arange(1, 7), 200)
    a, g = segment_sets(pts, inst, 6, 64)
    b, h = segment_sets(rotate_z(pts, 1.1), inst, 6, 64)              # the same scan, turned about z
    assert np.allclose(a, b, atol=1e-4) and np.allclose(g, h, atol=1e-4)
    assert np.allclose(g[:3, 5], 3 / 12 ** 0.5, atol=0.08) and np.all(g[3:, 5] < 0.05)   # height spread: poles, patches
    assert np.allclose(g[:, 2], np.log(200))
    # poles -> token e0, patches -> e1; named at unseen azimuths and ranges
    train = [_shapes(rng, 40, k) for k in (0, 1)]
    sets, glob = segment_sets(np.concatenate(train[0] + train[1]), np.repeat(np.arange(1, 81), 200), 80, 128)
    tokens = np.repeat(np.eye(2, 8, dtype=np.float32), 40, axis=0)
    namer = fit_namer(sets, glob, tokens, set_points=32, steps=150, seed=0)
    test = _shapes(rng, 10, 0) + _shapes(rng, 10, 1)
    y = namer.name_segments(np.concatenate(test), np.repeat(np.arange(1, 21), 200), 20)
    assert np.array_equal(y[:, :2].argmax(1), np.repeat([0, 1], 10))
    assert np.allclose(np.linalg.norm(y, axis=1), 1, atol=1e-5)
    again = fit_namer(sets, glob, tokens, set_points=32, steps=150, seed=0)
    assert np.array_equal(again.name_segments(np.concatenate(test), np.repeat(np.arange(1, 21), 200), 20), y)


def test_refit_fits_a_segment_namer_that_names_the_segments(tmp_path, one_torch_thread):
    from sal_lite.model.data import Sample
    from sal_lite.model.infer import load_model, predict_points
    from sal_lite.model.namer import SHARPEN, segment_sets
    from sal_lite.model.network import SALModel
    from sal_lite.model.presets import CLASSROOM, replace
    from sal_lite.model.token_refit import refit_token_head
    from sal_lite.model.train import train
    preset = replace(CLASSROOM, model=replace(CLASSROOM.model, num_queries=8))
    torch.manual_seed(0)
    model = SALModel(preset.model, 8)
    ckpt = tmp_path / "m.pt"
    torch.save({"model": model.state_dict(), "preset": preset.to_dict(), "token_dim": 8, "epoch": 1}, ckpt)
    rng = np.random.default_rng(2)
    pts = np.c_[rng.uniform(-20, 20, (3000, 3)), rng.uniform(0, 1, 3000)].astype(np.float32)
    m, _ = load_model(ckpt)
    inst, _ = predict_points(m, pts)
    s = Sample(pts, inst.astype(np.int64), np.eye(int(inst.max()), 8, dtype=np.float32))
    info = refit_token_head(ckpt, [s], tmp_path / "r.pt", steps=20, min_points=1, rotations=1, progress=False,
                            namer=16, namer_steps=20)
    assert info["namer"]["set_points"] == 16 and info["namer"]["teacher_segments"] == int(inst.max())
    new = torch.load(tmp_path / "r.pt", weights_only=True)
    added = set(new["model"]) - set(model.state_dict())
    assert {k.split(".")[0] for k in added} == {"decoder", "namer"} and new["preset"]["model"]["segment_namer"] == 16
    named, _ = load_model(tmp_path / "r.pt")
    inst2, tok2 = predict_points(named, pts)
    assert np.array_equal(inst2, inst)                                     # segments unchanged
    assert np.array_equal(tok2, named.namer.name_segments(pts, inst2, int(inst2.max())))
    # the calibration's means: the namer's raw tokens of the scan's predicted segments, the teacher's tokens
    nm = named.namer
    raw = nm.raw_tokens(*segment_sets(pts, inst2, int(inst2.max()), 16))
    assert info["namer"]["sharpen"] == SHARPEN and info["namer"]["calibration_segments"] == int(inst2.max())
    assert np.allclose(nm.namer_mean.numpy(), raw.numpy().mean(0), atol=1e-5)
    assert np.allclose(nm.teacher_mean.numpy(), s.tokens.mean(0), atol=1e-6)
    assert np.allclose(tok2, nm.calibrate(raw).numpy(), atol=1e-6) and not np.allclose(tok2, raw.numpy(), atol=1e-3)
    query, _ = load_model(tmp_path / "r.pt", token_head="query")          # the refitted query head's tokens
    assert query.namer is None and not np.allclose(predict_points(query, pts)[1], tok2)
    with pytest.raises(ValueError, match="segment_namer is fitted by refit-tokens"):
        train(replace(preset, model=replace(preset.model, segment_namer=16)), [s], tmp_path / "t.pt", progress=False)


def test_calibration_moves_tokens_off_the_namers_mean_onto_the_teachers():
    """Raw tokens that all lean to one generic direction (index 4) are named by it; calibrated, each
    is named by its own class again; sharpen 0 leaves them raw."""
    from sal_lite.model.namer import SegmentNamer
    e = np.eye(8, dtype=np.float32)
    raw = 0.8 * e[4] + 0.3 * e[:4]
    raw = torch.from_numpy(raw / np.linalg.norm(raw, axis=1, keepdims=True))
    teacher = 0.3 * e[4] + 0.9 * e[:4]
    texts = e[:5]
    nm = SegmentNamer(8)
    assert np.array_equal((nm.calibrate(raw).numpy() @ texts.T).argmax(1), [4, 4, 4, 4])   # uncalibrated
    nm.set_calibration(raw, teacher, sharpen=1.25)
    cal = nm.calibrate(raw).numpy()
    assert np.array_equal((cal @ texts.T).argmax(1), [0, 1, 2, 3])
    assert np.allclose(np.linalg.norm(cal, axis=1), 1, atol=1e-6)
    expect = teacher.mean(0) / np.linalg.norm(teacher, axis=1).mean() + 1.25 * (raw.numpy() - raw.numpy().mean(0))
    assert np.allclose(cal, expect / np.linalg.norm(expect, axis=1, keepdims=True), atol=1e-5)
    nm.set_calibration(raw, teacher, sharpen=0)
    assert torch.equal(nm.calibrate(raw), raw)
    with pytest.raises(ValueError, match="namer calibration"):
        nm.set_calibration(raw[:0], teacher, sharpen=1.25)
