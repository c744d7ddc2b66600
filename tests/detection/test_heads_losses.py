import numpy as np
import torch

from perception.detection.box_coder import decode_boxes, encode_boxes
from perception.detection.config import LossConfig, PostConfig
from perception.detection.denoising import make_denoising_queries
from perception.detection.losses import sigmoid_focal_loss
from perception.detection.matching import hungarian_match
from perception.detection.postprocess import circle_nms, decode_detections


def test_box_code_round_trip():
    boxes = torch.tensor([[1.0, -2.0, 0.3, 4.0, 1.8, 1.5, 3.1], [0.0, 0.0, 0.0, 0.6, 0.6, 1.7, -1.0]])
    torch.testing.assert_close(decode_boxes(encode_boxes(boxes)), boxes)


def test_focal_loss_matches_formula():
    logits = torch.tensor([[2.0, -1.0]])
    target = torch.tensor([[1.0, 0.0]])
    p = torch.sigmoid(logits)
    a, g = 0.25, 2.0
    expected = -a * (1 - p[0, 0]) ** g * torch.log(p[0, 0]) - (1 - a) * p[0, 1] ** g * torch.log(1 - p[0, 1])
    torch.testing.assert_close(sigmoid_focal_loss(logits, target, a, g), expected)


def test_hungarian_matches_the_obvious_assignment():
    cfg = LossConfig()
    gt = encode_boxes(torch.tensor([[5.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0], [0.0, 5.0, 0.0, 1.0, 1.0, 1.0, 0.0]]))
    pred = torch.stack([gt[1] + 0.05, torch.zeros(8), gt[0] - 0.05])
    logits = torch.tensor([[3.0, -3.0], [0.0, 0.0], [-3.0, 3.0]])
    qi, gi = hungarian_match(logits, pred, torch.tensor([1, 0]), gt, cfg)
    assert dict(zip(qi.tolist(), gi.tolist(), strict=True)) == {0: 1, 2: 0}


def test_denoising_queries_and_attention_mask():
    boxes = [
        torch.tensor([[5.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0], [2.0, 1.0, 0.0, 1.0, 1.0, 1.0, 0.0]]),
        torch.tensor([[3.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0]]),
    ]
    labels = [torch.tensor([0, 1]), torch.tensor([2])]
    codes = [encode_boxes(b) for b in boxes]
    rng = (0.0, -5.0, -1.0, 10.0, 5.0, 2.0)
    dn = make_denoising_queries(boxes, labels, codes, 3, 1.0, 0.75, 4, 3, rng, torch.Generator().manual_seed(0))
    assert dn.count == 6 and dn.attn_mask.shape == (2, 10, 10)
    # noisy centres stay within half a box of the truth
    metric = torch.tensor(rng[:3]) + dn.ref * (torch.tensor(rng[3:]) - torch.tensor(rng[:3]))
    assert (metric[0, 0, :2] - boxes[0][0, :2]).abs().max() <= 0.5 + 1e-5
    m = dn.attn_mask[0]
    assert not m[0, 1] and m[0, 2]  # same group visible, other group blocked
    assert m[6:, :6].all() and not m[6:, 6:].any()  # matching queries never see denoising ones
    assert not m[:6, 6:].any()
    m1 = dn.attn_mask[1]
    assert (dn.labels[1, 1::2] == -1).all() and m1[:, 1][torch.arange(10) != 1].all()  # padding slot hidden
    assert set(dn.labels[0].tolist()) <= {0, 1, 3}


def test_decode_top_k_and_threshold():
    logits = torch.full((5, 2), -10.0)
    logits[1, 0], logits[3, 1] = 3.0, 1.0
    code = encode_boxes(torch.tensor([[float(i), 0.0, 0.0, 1.0, 1.0, 1.0, 0.5] for i in range(5)]))
    from perception.core.classes import ObjectClass

    det = decode_detections(logits, code, (ObjectClass.PEDESTRIAN, ObjectClass.CYCLIST), PostConfig(3, 0.5))
    assert len(det) == 2 and det.labels.tolist() == [0, 2]
    np.testing.assert_allclose(det.boxes[:, 0], [1.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(det.boxes[:, 6], [0.5, 0.5], atol=1e-6)
    assert (np.diff(det.scores) <= 0).all()


def test_circle_nms_per_class():
    c = np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.0], [2.0, 0.0]])
    keep = circle_nms(c, np.array([0.9, 0.8, 0.7, 0.6]), np.array([0, 0, 1, 0]), 0.55)
    assert keep.tolist() == [0, 2, 3]
