"""LiteCLIP, per-mask crops/tokens, prompt vocabularies (paper §3.2, App. A.1, Table E.1)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from sal_lite.data.labels import CLASS_NAMES
from sal_lite.prompt import vocab as V
from sal_lite.tokens import crops as C
from sal_lite.tokens import get_encoder, mask_crops, mask_tokens, record_from_mask, zeroshot
from sal_lite.tokens.dataset import CropSet, drawn_scene, image_cropset
from sal_lite.tokens.captions import colour_word, gt_regions
from sal_lite.tokens.liteclip import LiteCLIPConfig, LiteCLIPEncoder, WordTokenizer, split_words
from sal_lite.tokens.train import contrastive_loss, train_liteclip


@pytest.fixture(scope="module")
def enc():
    return get_encoder("liteclip")


def test_vocabularies_match_paper_table():
    assert tuple(V.SEMANTIC_KITTI) == CLASS_NAMES
    assert V.SEMANTIC_KITTI["car"] == ("car", "jeep", "SUV", "van")
    assert len(V.NUSCENES) == 16 and V.NUSCENES["manmade"][-1] == "bench"
    # Table E.1's super-class lists are the union of their SemanticKITTI members' prompts
    # (+ nuScenes'), except "lane" (road), which the table leaves out
    for sup, members in V.SUPER_CLASS_MEMBERS.items():
        union = {p for c in members for p in V.SEMANTIC_KITTI[c]}
        assert union - set(V.SUPER_CLASSES[sup]) == ({"lane"} if sup == "ground" else set())
        assert V.SUPER_CLASSES[sup][0] == sup
    assert sorted(c for m in V.SUPER_CLASS_MEMBERS.values() for c in m) == sorted(CLASS_NAMES)
    assert V.get_vocabulary("semantic_kitti", engineered=False)["car"] == ("car",)
    assert V.expand_templates("car")[0] == "a photo of a car."
    with pytest.raises(ValueError, match="unknown vocabulary"):
        V.get_vocabulary("waymo")


def test_tokenizer_splits_and_warns_on_unknown_words():
    assert split_words("a photo of a Traffic-Sign.") == ["a", "photo", "of", "a", "traffic", "sign"]
    tok = WordTokenizer(["a", "car", "photo"], max_words=4)
    with pytest.warns(UserWarning, match=r"\['spaceship', 'zebra'\]"):
        ids = tok(["a zebra car", "spaceship"])
    assert ids[0].tolist() == [tok.index["a"], tok.index["car"], 0, 0]
    assert ids[1].tolist() == [tok.index["<unk>"], 0, 0, 0]


def test_shipped_encoder_knows_every_prompt(enc):
    prompts = [p for v in (V.SEMANTIC_KITTI, V.NUSCENES, V.SUPER_CLASSES) for ps in v.values()
               for p in ps] + list(V.OOV_NAMES) + [V.BACKGROUND_PROMPT]
    sentences = [s for p in prompts for s in V.expand_templates(p)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        emb = enc.encode_text(sentences)
    np.testing.assert_allclose(np.linalg.norm(emb, axis=1), 1.0, atol=1e-5)
    assert emb.dtype == np.float32 and emb.shape == (len(sentences), enc.dim)
    with pytest.warns(UserWarning, match="unicorn"):
        enc.encode_text(["a photo of a unicorn."])


def test_square_box_and_crop_modes_by_hand():
    assert C.square_box([10, 20, 40, 20], context=0.25) == (0, 0, 60, 60)   # centre (30, 30), side 60
    img = np.arange(30 * 40 * 3, dtype=np.uint8).reshape(30, 40, 3)
    seg = np.zeros((30, 40), bool)
    seg[5:15, 8:28] = True
    rec = record_from_mask(seg)
    assert rec["bbox"] == [8, 5, 20, 10] and rec["area"] == 200
    keep = C.mask_crop(img, rec, "keep", context=0.25)
    dim = C.mask_crop(img, rec, "dim", context=0.25)
    x0, y0, x1, y1 = C.square_box(rec["bbox"], 0.25)       # (3, -5, 33, 25): leaves the top
    assert keep.shape == (30, 30, 3) and y0 < 0
    np.testing.assert_array_equal(keep[-y0:, :], img[0:y1, x0:x1])
    assert (keep[:-y0] == C.GREY).all()                     # outside the image: grey
    inside = seg[0:y1, x0:x1]
    np.testing.assert_array_equal(dim[-y0:][inside], img[0:y1, x0:x1][inside])
    v = img[0:y1, x0:x1][~inside].astype(float)
    np.testing.assert_array_equal(dim[-y0:][~inside], np.round(0.3 * v + 0.7 * 127).astype(np.uint8))
    with pytest.raises(ValueError, match="crop mode"):
        C.mask_crop(img, rec, "blur")
    with pytest.raises(ValueError, match=r"mask 0: segmentation must be \(30, 40\) bool"):
        mask_crops(img, [{"segmentation": seg[:5], "bbox": [0, 0, 1, 1]}])


def test_mask_tokens_one_crop_per_mask_and_deterministic(enc):
    img, regions = drawn_scene(np.random.default_rng(3))
    masks = [r[0] for r in regions]
    tok = mask_tokens(enc, img, masks, mode="dim")
    assert tok.shape == (len(masks), enc.dim)
    np.testing.assert_allclose(np.linalg.norm(tok, axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(tok, mask_tokens(enc, img, masks, mode="dim"))
    np.testing.assert_allclose(tok[2], enc.encode_image([C.mask_crop(img, masks[2], "dim")])[0],
                               atol=1e-5)                   # batching does not change a token
    assert not np.allclose(tok, mask_tokens(enc, img, masks, mode="keep"))
    assert mask_tokens(enc, img, [], mode="dim").shape == (0, enc.dim)


def test_class_scores_match_brute_force(enc):
    tokens = enc.encode_image(list(drawn_cropset(4, seed=5).crops))
    voc = {c: V.SEMANTIC_KITTI[c] for c in ("car", "road", "vegetation")}
    got = zeroshot.class_scores(enc, tokens, voc)
    want = np.zeros_like(got)
    for ci, prompts in enumerate(voc.values()):
        for p in prompts:
            t = enc.encode_text(V.expand_templates(p)).mean(0)
            want[:, ci] = np.maximum(want[:, ci] if p != prompts[0] else -2, tokens @ (t / np.linalg.norm(t)))
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_contrastive_loss_equals_clip_loss_for_distinct_captions():
    g = torch.Generator().manual_seed(0)
    f = torch.nn.functional.normalize(torch.randn(5, 8, generator=g), dim=1)
    t = torch.nn.functional.normalize(torch.randn(5, 8, generator=g), dim=1)
    scale = torch.tensor(2.0)
    logits = scale.exp() * f @ t.T
    ar = torch.arange(5)
    clip = 0.5 * (torch.nn.functional.cross_entropy(logits, ar) + torch.nn.functional.cross_entropy(logits.T, ar))
    ids = ar[:, None].repeat(1, 3) + 2
    assert torch.allclose(contrastive_loss(f, t, scale, ids), clip)
    ids[1] = ids[0]                                           # captions 0, 1 are the same text
    want_row0 = -(0.5 * logits[0].log_softmax(0)[:2]).sum()
    loss_i = torch.stack([want_row0, -(0.5 * logits[1].log_softmax(0)[:2]).sum()]
                         + [-logits[i].log_softmax(0)[i] for i in range(2, 5)]).mean()
    loss_t = torch.stack([-(0.5 * logits.T[i].log_softmax(0)[:2]).sum() for i in range(2)]
                         + [-logits.T[i].log_softmax(0)[i] for i in range(2, 5)]).mean()
    assert torch.allclose(contrastive_loss(f, t, scale, ids), 0.5 * (loss_i + loss_t))


def drawn_cropset(n: int, seed: int, views: int | None = None) -> CropSet:
    rng, size = np.random.default_rng(seed), LiteCLIPConfig().image_size
    sets = [image_cropset(*drawn_scene(rng), size, rng if views else None, views=views or 1)
            for _ in range(n)]
    return CropSet.concat(sets, size)


def test_gt_regions_by_hand():
    sem = np.zeros((20, 30), np.uint16)
    inst = np.zeros((20, 30), np.uint16)
    sem[10:, :] = 40                          # road (learning 9): one component
    sem[0:4, 0:5] = 50; sem[0:4, 20:30] = 50  # building: two components, 20 and 40 px
    sem[12:16, 2:8], inst[12:16, 2:8] = 10, 7          # a car instance on the road, 24 px
    sem[5:8, 10:14], inst[5:8, 10:14] = 99, 9          # a trash bin (other-object), 12 px
    sem[5:6, 20:22], inst[5:6, 20:22] = 30, 11         # a 2 px person: below min_area
    image = np.zeros((20, 30, 3), np.uint8); image[12:16, 2:8] = (200, 20, 20)
    instances = {"7": {"name": "car", "label": 10}, "9": {"name": "trash bin", "label": 99},
                 "11": {"name": "person", "label": 30}}
    regs = gt_regions(sem, inst, instances, min_area=10, image=image)
    got = sorted((r[1], r[2], r[0]["area"], r[3]) for r in regs)
    assert got == [("building", "building", 20, None), ("building", "building", 40, None),
                   ("car", "car", 24, "red"), ("road", "road", 300 - 24, None),
                   ("trash bin", None, 12, "black")]
    assert colour_word(np.array([[20, 40, 200]], np.uint8)) == "blue"
    assert colour_word(np.array([[240, 240, 240]], np.uint8)) == "white"


def test_training_learns_drawn_classes_and_is_deterministic():
    data = drawn_cropset(80, seed=0, views=2)
    model, hist = train_liteclip(data, epochs=4, batch=50, lr=2e-3, weight_decay=1e-4, seed=7, threads=1)
    assert hist["loss"][-1] < hist["loss"][0] - 0.3
    enc = LiteCLIPEncoder(model)
    held = drawn_cropset(20, seed=99)
    names = ["road", "building", "vegetation", "car", "pole"]
    pred = zeroshot.classify(enc, enc.encode_image(list(held.crops)), {n: (n,) for n in names})
    acc = zeroshot.top1_accuracy(pred, [names.index(k) for k in held.klasses])
    assert acc >= 0.8, f"held-out drawn-crop accuracy {acc:.2f} (chance 0.2)"
    small = CropSet(data.crops[:64], data.names[:64], data.klasses[:64], data.colours[:64])
    m1, _ = train_liteclip(small, epochs=1, batch=32, lr=2e-3, weight_decay=1e-4, seed=1, threads=1)
    m2, _ = train_liteclip(small, epochs=1, batch=32, lr=2e-3, weight_decay=1e-4, seed=1, threads=1)
    for (k, a), b in zip(m1.state_dict().items(), m2.state_dict().values()):
        assert torch.equal(a, b), k


def test_get_encoder_backend_selection(monkeypatch, tmp_path):
    monkeypatch.setenv("SAL_CLIP_BACKEND", "nope")
    with pytest.raises(ValueError, match="'nope'"):
        get_encoder()
    monkeypatch.setenv("SAL_CLIP_BACKEND", "liteclip")
    monkeypatch.setenv("SAL_CLIP_CHECKPOINT", str(tmp_path / "missing.pt"))
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        get_encoder()
    monkeypatch.delenv("SAL_CLIP_CHECKPOINT")
    with pytest.raises(ValueError, match=r"crop 0: expected \(h, w, 3\) uint8"):
        get_encoder().encode_image([np.zeros((4, 4), np.uint8)])


def test_train_clip_cli_writes_the_library_model(tmp_path):
    import argparse
    from sal_lite.tokens import train as T
    p = argparse.ArgumentParser()
    T.add_arguments(p)
    out = tmp_path / "lc.pt"
    assert T.run(p.parse_args(["--source", "drawn", "--preset", "smoke", "--seed", "3",
                               "--threads", "1", "--out", str(out)])) == 0
    enc = LiteCLIPEncoder.load(out)
    assert enc.meta["seed"] == 3 and enc.meta["preset_values"] == T.PRESETS["smoke"]
    data = T._build("drawn", T.PRESETS["smoke"]["scenes"], T.TRAIN_SEED0, T.PRESETS["smoke"]["views"],
                    LiteCLIPConfig().image_size)
    model, _ = train_liteclip(data, seed=3, threads=1, **T.PRESETS["smoke"])
    for (k, a), b in zip(model.state_dict().items(), enc.model.state_dict().values()):
        assert torch.equal(a, b), k
