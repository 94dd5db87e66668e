"""Training: a tiny RetinaNet learns a synthetic image; seeded and resumable."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import torch

from eyesky.detect.boxes import level_anchors
from eyesky.detect.data import Sample, load_samples
from eyesky.detect.losses import assign, detection_loss
from eyesky.detect.model import ModelSpec
from eyesky.detect.train import TrainConfig, checkpoint_path, fit, train_detector

TINY = ModelSpec(
    "tiny", stem=(8,), widths=(8, 8, 16, 16), blocks=(1, 1, 1, 1), fpn=16, head_convs=1,
    head_width=16,
)  # fmt: skip
CFG = TrainConfig(steps=40, batch=2, crop=128, warmup=5, lr=5e-3, checkpoint_every=10)


def synthetic_sample(tmp: Path, seed: int = 0) -> Sample:
    """A 128 x 128 grey image with a 'pedestrian', a 'car' and a 'bus' painted on it."""
    rng = np.random.default_rng(seed)
    img = (90 + rng.integers(0, 20, (128, 128, 3))).astype(np.uint8)
    objects = [((10, 10, 12, 24), 0), ((60, 40, 30, 16), 1), ((88, 88, 24, 24), 4)]
    colours = {0: (30, 200, 240), 1: (200, 40, 40), 4: (40, 40, 200)}
    for (x, y, w, h), c in objects:
        cv2.rectangle(img, (x, y), (x + w, y + h), colours[c], -1)
    path = tmp / "synthetic.png"
    cv2.imwrite(str(path), img)
    boxes = np.array([[x, y, x + w, y + h] for (x, y, w, h), _ in objects], float)
    return Sample(path, boxes, np.array([c for _, c in objects]), np.zeros((0, 4)))


def _loss_on(model, s: Sample) -> float:
    x = torch.from_numpy(s.read()).permute(2, 0, 1)[None].float().contiguous()
    model.eval()
    with torch.no_grad():
        logits, deltas, shapes = model(x)
    a = torch.cat(level_anchors(model.spec.anchors, shapes))
    t = assign(a, torch.as_tensor(s.boxes, dtype=torch.float32), torch.as_tensor(s.labels))
    return float(detection_loss(logits, deltas, a, [t])[0])


def test_a_tiny_model_learns_a_synthetic_image(tmp_path):
    s = synthetic_sample(tmp_path)
    torch.manual_seed(CFG.seed)
    from eyesky.detect.model import RetinaNet

    before = _loss_on(RetinaNet(TINY), s)  # the same initial weights fit() starts from
    # 80 steps: after 40 the loss was 0.82x on one CPU and under 0.8x on another (the float
    # kernels differ by CPU); after 80 it is 0.44x.
    res = fit([s], dataclasses.replace(CFG, steps=80), spec=TINY)
    after = _loss_on(res.model, s)
    assert after < 0.8 * before, (before, after)
    assert np.mean(res.losses[-10:]) < np.mean(res.losses[:10])


def test_same_seed_same_weights_and_resume_continues_exactly(tmp_path):
    s = synthetic_sample(tmp_path)
    cfg = TrainConfig(steps=6, batch=2, crop=96, warmup=2, checkpoint_every=3)
    full = fit([s], cfg, spec=TINY, checkpoint=tmp_path / "a.ckpt").model.state_dict()
    again = fit([s], cfg, spec=TINY).model.state_dict()
    for k in full:
        assert torch.equal(full[k], again[k]), k
    # stop after 3 steps, resume from the checkpoint to 6: the same weights
    fit([s], TrainConfig(**{**cfg.__dict__, "steps": 3}), spec=TINY, checkpoint=tmp_path / "b.ckpt")
    res = fit([s], cfg, spec=TINY, checkpoint=tmp_path / "b.ckpt", resume=True)
    assert res.resumed_from == 3
    for k, v in res.model.state_dict().items():
        assert torch.equal(v, full[k]), k


def test_train_detector_on_a_visdrone_det_folder(tmp_path):
    """VisDrone-DET columns l,t,w,h,score,category,truncation,occlusion; ignored rows kept as
    ignore regions; the weights file and its checkpoint are written."""
    root = tmp_path / "det"
    (root / "images").mkdir(parents=True)
    (root / "annotations").mkdir()
    s = synthetic_sample(tmp_path)
    cv2.imwrite(str(root / "images" / "0001.jpg"), s.read())
    (root / "annotations" / "0001.txt").write_text(
        "10,10,12,24,1,1,0,0\n60,40,30,16,1,4,0,1\n88,88,24,24,1,9,0,0\n"
        "0,100,20,20,0,0,0,0\n100,0,10,10,1,3,0,0\n"
    )
    (samples,) = load_samples([root])
    assert samples.labels.tolist() == [0, 1, 4]  # pedestrian, car, bus
    assert len(samples.ignore) == 2  # the ignored region and the bicycle
    out = tmp_path / "w.pt"
    cfg = TrainConfig(size="small", steps=2, batch=1, crop=96, warmup=1, checkpoint_every=1)
    seen = []
    res = train_detector([tmp_path / "det"], out, cfg, progress=lambda d, t, i: seen.append(d))
    assert out.is_file() and checkpoint_path(out).is_file()
    assert seen == [1, 2] and len(res.losses) == 2


def test_flight_samples_follow_the_ground_truth(tmp_path):
    from eyesky.detect.data import MIN_HEIGHT_PX, MIN_VISIBILITY, flight_samples
    from eyesky.io.detections import read_ground_truth
    from eyesky.sim import simulate_flight

    sim = simulate_flight(tmp_path / "f", scene="campus", seed=1, frames=3, width=480, height=270)
    gt = read_ground_truth(sim.gt_dir / "gt.txt")
    samples = flight_samples(sim.root)
    assert [s.path.name for s in samples] == ["000001.jpg", "000002.jpg", "000003.jpg"]
    for k, s in enumerate(samples, start=1):
        g = gt.select(gt.frame == k)
        learn = (g.visibility >= MIN_VISIBILITY) & (g.ltwh[:, 3] >= MIN_HEIGHT_PX)
        assert len(s.boxes) == learn.sum() and len(s.ignore) == (~learn).sum()
        np.testing.assert_allclose(s.boxes[:, 2:] - s.boxes[:, :2], g.ltwh[learn, 2:])
        want = {1: 0, 4: 1, 9: 4}  # pedestrian, car, bus -> the detector's class index
        assert s.labels.tolist() == [want[int(c)] for c in g.category[learn]]
    assert len(flight_samples(sim.root, every=2)) == 2
