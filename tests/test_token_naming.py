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
    info = refit_token_head(ckpt, [s], tmp_path / "r.pt", steps=50, min_points=1, rotations=1, progress=False)
    assert info["pairs"] == len(emb)
    new = torch.load(tmp_path / "r.pt", weights_only=True)
    old = model.state_dict()
    changed = {k for k in old if not torch.equal(old[k], new["model"][k])}
    assert changed and all(k.startswith("decoder.heads.token.") for k in changed)
    m2, _ = load_model(tmp_path / "r.pt")
    assert np.array_equal(predict_points(m2, pts)[0], inst)
