"""sal_lite.evaluate.tokens: matched-token cosine and token spread (the token-collapse measurement)."""
import numpy as np
import pytest

from sal_lite.evaluate.tokens import match_segments, token_agreement


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_match_segments_needs_iou_above_half():
    teacher = np.repeat([1, 2, 3], 100)
    pred = np.repeat([1, 2, 0], 100)
    pred[100:160] = 3                                    # segment 2: 40 of 100 points left -> IoU 0.4
    assert match_segments(pred, teacher) == [(1, 1), (3, 2)]   # 3 covers 60 of teacher 2: IoU 0.6
    assert match_segments(pred, teacher, min_points=101) == []


def test_copied_tokens_agree_and_a_collapsed_head_is_measured():
    teacher_ids = np.repeat([1, 2, 3, 4], 60)
    t_tok = np.eye(4, 8)                                 # orthogonal teacher tokens: mean pairwise cos 0
    good = token_agreement([(teacher_ids, t_tok)], [(teacher_ids, t_tok)])
    assert good.cos_matched == pytest.approx(1.0) and good.n_matched == 4 and good.n_teacher == 4
    assert good.spread_pred == pytest.approx(0.0) and good.spread_teacher == pytest.approx(0.0)
    mean = np.ones(8) / np.sqrt(8)
    collapsed = _unit(0.2 * t_tok + mean)                # every token pulled towards one direction
    bad = token_agreement([(teacher_ids, collapsed)], [(teacher_ids, t_tok)])
    assert bad.spread_pred > 0.8 and bad.spread_teacher == pytest.approx(0.0)
    assert bad.cos_matched < 0.6
    assert bad.cos_matched_centred == pytest.approx(1.0)   # the residual direction is still the teacher's


def test_mask_restricts_the_measurement():
    ids = np.repeat([1, 2], 60)
    tok = np.eye(2, 4)
    m = np.r_[np.ones(60, bool), np.zeros(60, bool)]
    r = token_agreement([(ids, tok)], [(ids, tok)], [m])
    assert r.n_teacher == 1 and r.n_matched == 1 and np.isnan(r.spread_pred)
    with pytest.raises(ValueError, match="points"):
        token_agreement([(ids[:10], tok)], [(ids, tok)])


def test_recentre_undoes_a_shared_offset():
    from sal_lite.evaluate.tokens import mean_token, recentre
    t_tok = np.eye(4, 8)
    offset = np.ones(8) / np.sqrt(8)
    collapsed = _unit(0.3 * t_tok + offset)
    fixed = recentre(collapsed, mean_token([collapsed]), mean_token([t_tok]))
    ids = np.repeat([1, 2, 3, 4], 60)
    before = token_agreement([(ids, collapsed)], [(ids, t_tok)])
    after = token_agreement([(ids, fixed)], [(ids, t_tok)])
    assert after.cos_matched > before.cos_matched + 0.2           # the shared offset no longer dominates
    assert after.cos_matched_centred == pytest.approx(1.0)        # the per-token direction is untouched
    m = fixed.mean(0)
    assert m @ offset / np.linalg.norm(m) < 0.9                   # the output's mean is no longer the offset
    assert np.allclose(np.linalg.norm(fixed, axis=1), 1, atol=1e-6)
    with pytest.raises(ValueError, match="no tokens"):
        mean_token([np.zeros((0, 8))])
