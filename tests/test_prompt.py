"""Zero-shot prompting (paper §3.4, §4.3-4.4, App. A.3): classification, super-classes,
any-text queries with "other", the lifted baseline, zero-shot LPS, CLI ``prompt``.

Tokens are built from the real LiteCLIP text tower (``encoder.encode_text`` of known prompts),
so a token equal to a prompt's embedding must be classified as that prompt's class.
"""
from __future__ import annotations

import argparse
import itertools

import numpy as np
import pytest

from sal_lite.data import Camera, Frame
from sal_lite.data.kitti import write_frame, write_rig
from sal_lite.data.labels import CLASS_NAMES, encode_labels
from sal_lite.evaluate import evaluate_sequence
from sal_lite.lidar.pseudo_io import write_pseudo
from sal_lite.commands import prompt as prompt_cli
from sal_lite.prompt import lps, query as Q, vocab as V, zeroshot as Z
from sal_lite.tokens import get_encoder
from sal_lite.tokens.zeroshot import prompt_embeddings


@pytest.fixture(scope="module")
def enc():
    return get_encoder("liteclip")


def emb(enc, prompts):
    """(P, D) tokens equal to the template-averaged text embeddings of ``prompts``."""
    return prompt_embeddings(enc, list(prompts))


# ------------------------------------------------------------------ classification
@pytest.mark.parametrize("name", ["semantic_kitti", "nuscenes", "super"])
def test_every_prompt_token_is_classified_as_its_class(enc, name):
    vocab = V.get_vocabulary(name)
    owner = [c for c, ps in enumerate(vocab.values()) for _ in ps]
    prompts = [p for ps in vocab.values() for p in ps]
    shared = {p for p in prompts if prompts.count(p) > 1}
    keep = [i for i, p in enumerate(prompts) if p not in shared]
    idx, scores = Z.classify_tokens(emb(enc, [prompts[i] for i in keep]), name, enc)
    assert idx.tolist() == [owner[i] for i in keep]
    np.testing.assert_allclose(scores[np.arange(len(keep)), idx], 1.0, atol=1e-5)


def test_class_scores_match_brute_force_for_each_aggregation(enc):
    tokens = np.random.default_rng(0).normal(size=(5, enc.dim)).astype(np.float32)
    vocab = {"car": V.SEMANTIC_KITTI["car"], "road": V.SEMANTIC_KITTI["road"],
             "pole": V.SEMANTIC_KITTI["pole"]}
    got = {r: Z.classify_tokens(tokens, vocab, enc, reduce=r)[1] for r in Z.REDUCE}
    unit = lambda v: v / np.linalg.norm(v)  # noqa: E731
    f = tokens / np.linalg.norm(tokens, axis=1, keepdims=True)
    for c, prompts in enumerate(vocab.values()):
        sent = [[enc.encode_text([tpl.format(p)])[0] for tpl in V.TEMPLATES] for p in prompts]
        per_prompt = [unit(np.mean(s, axis=0)) for s in sent]      # one sentence at a time
        for k in range(len(f)):
            want = {"max": max(f[k] @ t for t in per_prompt),
                    "mean": f[k] @ unit(np.mean(per_prompt, axis=0)),
                    "sentence_max": max(f[k] @ e for s in sent for e in s)}
            for r in Z.REDUCE:
                assert got[r][k, c] == pytest.approx(float(want[r]), abs=1e-5), r
    with pytest.raises(ValueError, match="reduce must be one of"):
        Z.classify_tokens(tokens, vocab, enc, reduce="median")


def test_prompt_engineering_switch_drops_synonyms(enc):
    jeep = emb(enc, ["jeep"])
    with_pe = Z.classify_tokens(jeep, "semantic_kitti", enc, prompt_engineering=True)[1]
    without = Z.classify_tokens(jeep, "semantic_kitti", enc, prompt_engineering=False)[1]
    car = CLASS_NAMES.index("car")
    assert with_pe[0, car] == pytest.approx(1.0, abs=1e-5)       # "jeep" is one of car's prompts
    assert without[0, car] == pytest.approx(float(jeep[0] @ emb(enc, ["car"])[0]), abs=1e-5)
    assert (with_pe >= without - 1e-6).all()        # class name is one of the engineered prompts


def test_text_embeddings_are_cached_per_encoder_vocab_and_switch(enc):
    calls = []

    class Counting:                      # delegates to the real encoder, counts text calls
        dim, name = enc.dim, enc.name

        def encode_text(self, prompts):
            calls.append(len(prompts))
            return enc.encode_text(prompts)

    c = Counting()
    tok = emb(enc, ["car", "road"])
    a = Z.classify_tokens(tok, "super", c)[1]
    b = Z.classify_tokens(tok, "super", c)[1]
    assert len(calls) == 1 and np.array_equal(a, b)
    Z.classify_tokens(tok, "super", c, prompt_engineering=False)
    assert len(calls) == 2 and calls[1] == 6 * len(V.TEMPLATES)


def test_token_size_mismatch_names_both_sizes(enc):
    with pytest.raises(ValueError, match=r"D = 768 .* D = 128"):
        Z.classify_tokens(np.ones((3, 768), np.float32), "semantic_kitti", enc)


# ------------------------------------------------------------------ label spaces, segmentation
def test_super_class_space_maps_gt_and_splits_things_from_stuff():
    sp = Z.label_space("super")
    assert sp.class_names == ("vehicle", "human", "ground", "structure", "nature", "object")
    assert sp.things == (1, 2) and sp.stuff == (3, 4, 5, 6)
    for s, (name, members) in enumerate(V.SUPER_CLASS_MEMBERS.items(), start=1):
        for m in members:
            assert sp.gt(np.array([CLASS_NAMES.index(m) + 1]))[0] == s
    assert sp.gt(np.array([0]))[0] == 0
    with pytest.raises(ValueError, match="no mapping to SemanticKITTI"):
        Z.label_space("nuscenes")


def test_zero_shot_segment_hand_made_scan(enc):
    tokens = emb(enc, ["car", "road", "pedestrian", "building", "car"])
    instance = np.array([0, 1, 1, 2, 2, 3, 4, 4, 5, 0])
    sem, inst = Z.zero_shot_segment(instance, tokens, enc)
    assert sem.tolist() == [0, 1, 1, 9, 9, 6, 13, 13, 1, 0]
    assert inst.tolist() == [0, 1, 1, 0, 0, 3, 0, 0, 5, 0]     # stuff -> one segment (id 0)
    sem_s, inst_s = Z.zero_shot_segment(instance, tokens, enc, "super")
    assert sem_s.tolist() == [0, 1, 1, 3, 3, 2, 4, 4, 1, 0]
    assert inst_s.tolist() == [0, 1, 1, 0, 0, 3, 0, 0, 5, 0]
    with pytest.raises(ValueError, match=r"expected \[0, 5\]"):
        Z.zero_shot_segment(np.array([0, 6]), tokens, enc)


# ------------------------------------------------------------------ queries
def test_query_with_background_other(enc):
    tokens = emb(enc, ["trash bin", "other", "bench", "trash bin"])
    assert Q.query(tokens[[0, 1, 3]], "trash bin", enc).tolist() == [0, -1, 0]
    assert Q.query(tokens, ["trash bin", "bench"], enc).tolist() == [0, -1, 1, 0]
    # without the background prompt a single text claims every instance (App. A.3)
    assert Q.query(tokens, ["trash bin"], enc, background=()).tolist() == [0, 0, 0, 0]
    s = Q.query_scores(tokens, ["trash bin"], enc)                 # (K, text + "other")
    assert Q.query(tokens, "trash bin", enc).tolist() == np.where(s[:, 0] > s[:, 1], 0, -1).tolist()
    assert Q.query_points(np.array([0, 1, 2, 3, 4]), np.array([0, -1, 1, 0])).tolist() == [-1, 0, -1, 1, 0]


@pytest.mark.parametrize("texts, msg", [([], "no text given"), ([""], "empty prompt"),
                                        (["   "], "empty prompt"),
                                        (["zebra qwerty"], r"only words unknown.*\['qwerty', 'zebra'\]")])
def test_query_bad_input(enc, texts, msg):
    with pytest.raises(ValueError, match=msg):
        Q.query(emb(enc, ["car"]), texts, enc)


def _brute_pr(instance, hit, gt, gt_ids, min_points):
    tp, matched_p, matched_g = 0, set(), set()
    p_ids = [i for i in np.unique(instance) if i > 0 and hit[i - 1]]
    for p, g in itertools.product(p_ids, gt_ids):
        a, b = instance == p, gt == g
        if (a & b).sum() / (a | b).sum() > 0.5:
            tp, matched_p, matched_g = tp + 1, matched_p | {p}, matched_g | {g}
    fp = sum((instance == p).sum() >= min_points for p in p_ids if p not in matched_p)
    fn = sum((gt == g).sum() >= min_points for g in gt_ids if g not in matched_g and (gt == g).any())
    return tp, fp, fn


@pytest.mark.parametrize("seed", range(6))
def test_instance_precision_recall_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    gt = rng.integers(0, 6, 400)
    instance = np.where(rng.random(400) < 0.8, gt, rng.integers(0, 8, 400))   # mostly aligned
    hit = rng.random(8) < 0.6
    gt_ids = [1, 3, 4]
    r = Q.instance_pr(instance, hit, gt, gt_ids, "x", min_points=30)
    assert (r.tp, r.fp, r.fn) == _brute_pr(instance, hit, gt, gt_ids, 30)


# ------------------------------------------------------------------ sequence: LPS, lifted baseline, CLI
SEGMENTS = [  # (GT original label, GT instance id, x of the segment centre (m), token prompt, name)
    (10, 1, 10.0, "car", "car"), (30, 2, 12.0, "pedestrian", "person"),
    (40, 0, 8.0, "road", None), (50, 0, -10.0, "building", None),
    (99, 5, 9.0, "trash bin", "trash bin")]


def _camera(image=True):
    T = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], float)
    P = np.array([[500, 0, 320, 0], [0, 500, 120, 0], [0, 0, 1, 0]], float)
    return Camera("image_2", P, T, (640, 240), np.zeros((240, 640, 3), np.uint8) if image else None)


@pytest.fixture(scope="module")
def scene(tmp_path_factory, enc):
    """A 2-scan sequence: 60 points per segment; the building lies behind the camera. Pseudo
    labels (lifted) cover the camera frustum only; 'sal' labels cover every point."""
    root = tmp_path_factory.mktemp("prompt") / "sequences" / "00"
    rng = np.random.default_rng(0)
    tokens = emb(enc, [s[3] for s in SEGMENTS])
    for sid in ("000000", "000001"):
        xyz = np.concatenate([np.c_[np.full(60, s[2]) + rng.uniform(-.2, .2, 60),
                                    rng.uniform(-1, 1, (60, 2))] for s in SEGMENTS])
        sem = np.repeat([s[0] for s in SEGMENTS], 60)
        gti = np.repeat([s[1] for s in SEGMENTS], 60)
        meta = {"instances": {str(s[1]): {"name": s[4]} for s in SEGMENTS if s[4]}}
        frame = Frame(np.c_[xyz, np.zeros(len(xyz))].astype(np.float32), encode_labels(sem, gti),
                      [_camera()], scan_id=sid, meta=meta)
        write_frame(root, frame)
        ids = np.repeat(np.arange(1, 6), 60)
        lifted = (np.searchsorted([1, 2, 3, 5], ids) + 1).astype(np.int32)   # ids 1, 2, 3, 4
        lifted[ids == 4] = 0                                        # the building is not seen
        write_pseudo(root / "pseudo" / f"{sid}.npz", lifted, tokens[[0, 1, 2, 4]], {})
        write_pseudo(root / "sal" / f"{sid}.npz", ids.astype(np.int32), tokens, {})
    write_rig(root, [_camera(False)])
    return root


def test_lifted_baseline_frustum_vs_full_cloud(scene, enc):
    frus = lps.evaluate_zero_shot(scene, scene / "pseudo", frustum=True, encoder=enc)
    full = lps.evaluate_zero_shot(scene, scene / "pseudo", frustum=False, encoder=enc)
    sal = lps.evaluate_zero_shot(scene, scene / "sal", frustum=False, encoder=enc)
    assert frus.pq_present == pytest.approx(1.0)                    # car, person, road all right
    assert frus.class_metrics("building")["fn"] == 0 and not frus.present[12]
    assert full.pq_present == pytest.approx(0.75)                   # building unseen: PQ 0 of 4
    assert full.class_metrics("building")["fn"] == 2 and full.miou_present == pytest.approx(0.75)
    assert sal.pq_present == pytest.approx(1.0)
    sem, inst = Z.lifted_baseline(scene / "pseudo" / "000000.npz", enc)
    assert (sem[180:240] == 0).all() and set(sem[:60]) == {1}


def test_super_classes_on_sequence(scene, enc):
    r = lps.evaluate_zero_shot(scene, scene / "sal", vocab="super", encoder=enc)
    assert r.class_names[:4] == ("vehicle", "human", "ground", "structure")
    assert r.present.tolist() == [True, True, True, True, False, False]
    assert r.pq_present == pytest.approx(1.0) and r.tp[:4].tolist() == [2, 2, 2, 2]


def test_label_files_score_the_same_in_the_evaluator(scene, enc, tmp_path):
    paths = lps.write_zero_shot_predictions(scene, scene / "pseudo", tmp_path, enc)
    assert [p.name for p in paths] == ["000000.label", "000001.label"]
    for frustum in (False, True):
        a = evaluate_sequence(scene, tmp_path, frustum=frustum)
        b = lps.evaluate_zero_shot(scene, scene / "pseudo", frustum=frustum, encoder=enc)
        np.testing.assert_allclose(a.class_pq, b.class_pq)
        np.testing.assert_array_equal(a.tp + a.fp + a.fn, b.tp + b.fp + b.fn)


def test_query_precision_recall_on_named_instances(scene, enc):
    res = lps.evaluate_queries(scene, scene / "sal", ["trash bin"], enc)["trash bin"]
    assert (res.tp, res.fn) == (2, 0) and res.recall == 1.0
    tokens = emb(enc, [s[3] for s in SEGMENTS])
    false_hits = int((Q.query(tokens, ["trash bin"], enc)[:4] == 0).sum())
    assert res.fp == 2 * false_hits


def _cli(argv):
    p = argparse.ArgumentParser()
    prompt_cli.add_arguments(p)
    return prompt_cli.run(p.parse_args(argv))


def test_cli_labels_query_prints_matches_and_writes_figure(scene, tmp_path, capsys, enc):
    out, labels = tmp_path / "q.png", tmp_path / "000001.npz"
    tokens = emb(enc, ["other"] * 4 + ["trash bin"])               # only id 5 can beat "other"
    write_pseudo(labels, np.repeat(np.arange(1, 6), 60).astype(np.int32), tokens, {})
    assert _cli(["--labels", str(labels), "--data", str(scene), "trash bin", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "'trash bin': 1 instance(s), 60 points; majority GT: trash bin x1" in text
    assert out.stat().st_size > 1000


def test_cli_bad_input_messages(scene, tmp_path, enc):
    base = ["--labels", str(scene / "sal" / "000000.npz"), "--data", str(scene)]
    with pytest.raises(ValueError, match="empty prompt"):
        _cli(base + [""])
    with pytest.raises(ValueError, match="only words unknown"):
        _cli(base + ["xyzzy"])
    bad = tmp_path / "000000.npz"
    write_pseudo(bad, np.ones(300, np.int32), np.ones((1, 768), np.float32), {})
    with pytest.raises(ValueError, match=r"D = 768 but the text encoder 'liteclip' embeds D = 128"):
        _cli(["--labels", str(bad), "--data", str(scene), "car"])
    with pytest.raises(ValueError, match="not in"):
        _cli(base[:2] + ["--data", str(scene), "--scan", "000009", "car"])
    with pytest.raises(ValueError, match=r"--camera CAM_X: .* has cameras \['image_2'\]"):
        _cli(base + ["--camera", "CAM_X", "car"])


def _checkpoint(path, token_dim):
    torch = pytest.importorskip("torch")
    try:
        from sal_lite.model.network import SALModel
        from sal_lite.model.presets import get_preset
    except ImportError as e:
        pytest.skip(f"sal_lite.model not importable: {e}")
    p = get_preset("classroom")
    torch.manual_seed(0)
    torch.save({"model": SALModel(p.model, token_dim).state_dict(), "preset": p.to_dict(),
                "token_dim": token_dim}, path)
    return path


def test_cli_checkpoint_with_wrong_token_size(scene, tmp_path):
    ck = _checkpoint(tmp_path / "m.pt", 768)
    with pytest.raises(ValueError, match=r"token_dim 768.*embeds D = 128"):
        _cli(["--ckpt", str(ck), "--data", str(scene), "--scan", "000000", "car"])


def test_cli_checkpoint_query_agrees_with_model_prediction(scene, tmp_path, enc, capsys):
    from sal_lite.data import load_sequence
    from sal_lite.model.infer import load_model, predict_points
    ck = _checkpoint(tmp_path / "m.pt", enc.dim)       # random weights: any output will do
    assert _cli(["--ckpt", str(ck), "--data", str(scene), "--scan", "000000", "car"]) == 0
    instance, tokens = predict_points(load_model(ck)[0], load_sequence(scene).frame(0).points)
    hit = np.flatnonzero(Q.query(tokens, ["car"], enc) == 0) + 1
    want = f"'car': {len(hit)} instance(s), {int(np.isin(instance, hit).sum())} points"
    assert want in capsys.readouterr().out


def test_sample_meta_names_point_at_gt_instances(samples_dir):
    from sal_lite.data import load_sequence
    root = samples_dir / "kitti" / "sequences" / "00"
    if not (root / "meta").is_dir():
        pytest.skip(f"{root}: synthetic samples with meta/ not present")
    frame = load_sequence(root).frame(0, images=False)
    named = {n for n in V.OOV_NAMES if Q.named_instances(frame.meta, n)}
    ids = [i for n in named for i in Q.named_instances(frame.meta, n)]
    assert named and np.isin(ids, frame.inst).any()


def test_query_coverage_says_where_a_named_object_is_lost(scene, enc):
    ok = lps.query_coverage(scene, scene / "sal", ["trash bin"], enc)["trash bin"]
    assert {k: ok[k] for k in ("objects", "in_frustum", "segmented", "found")} == \
        {"objects": 2, "in_frustum": 2, "segmented": 2, "found": 2} and ok["margin"] > 0
    tokens = emb(enc, [s[3] for s in SEGMENTS[:4]] + ["other"])       # segmented, but its token says "other"
    ids = np.repeat(np.arange(1, 6), 60)
    bad = lps.query_coverage(scene, lambda f: (ids, tokens), ["trash bin"], enc)["trash bin"]
    assert (bad["segmented"], bad["found"]) == (2, 0) and bad["margin"] < 0
    merged = np.where(ids == 5, 1, ids)                                # the trash bin merged into the car
    lost = lps.query_coverage(scene, lambda f: (merged, tokens), ["trash bin"], enc)["trash bin"]
    assert (lost["segmented"], lost["found"]) == (0, 0) and np.isnan(lost["margin"])
