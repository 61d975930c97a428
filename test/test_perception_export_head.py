"""The export's top-k-first end-to-end head (scripts/export_yolo.py): same detections, fewer
anchors decoded. Needs torch (the test venv has the CPU build); Ultralytics is not needed: a
head with the same interface stands in for ``v10Detect``, its own forward decoding every
anchor as Ultralytics documents it."""

from __future__ import annotations

import logging

import numpy as np
import pytest

torch = pytest.importorskip("torch")

NC, REG_MAX, IMGSZ = 5, 16, 64
STRIDES = (8.0, 16.0, 32.0)


class DFL(torch.nn.Module):
    """Expected bin of a softmax over ``reg_max`` bins per box side (Ultralytics' layout)."""

    def forward(self, x):
        b, _, a = x.shape
        p = x.view(b, 4, REG_MAX, a).softmax(2)
        return (p * torch.arange(REG_MAX, dtype=x.dtype)[:, None]).sum(2)


def reference_decode(boxes: np.ndarray, logits: np.ndarray, max_det: int) -> np.ndarray:
    """Every anchor decoded, then Ultralytics' end-to-end ranking: (max_det, 6) rows."""
    bins = boxes.reshape(4, REG_MAX, -1)
    e = np.exp(bins - bins.max(1, keepdims=True))
    dist = (e * np.arange(REG_MAX)[:, None]).sum(1) / e.sum(1)  # (4, n)
    centres, strides = [], []
    for s in STRIDES:
        side = int(IMGSZ // s)
        ys, xs = np.meshgrid(np.arange(side) + 0.5, np.arange(side) + 0.5, indexing="ij")
        centres.append(np.stack([xs.ravel(), ys.ravel()]))
        strides.append(np.full(side * side, s))
    c, st = np.concatenate(centres, 1), np.concatenate(strides)
    xyxy = np.concatenate([c - dist[:2], c + dist[2:]]) * st  # (4, n)
    scores = 1 / (1 + np.exp(-logits.astype(np.float64)))  # (nc, n)
    best = np.argsort(-scores.max(0), kind="stable")[:max_det]
    kept = scores[:, best].T  # (k, nc)
    flat = np.argsort(-kept.ravel(), kind="stable")[:max_det]
    anchor, label = best[flat // NC], flat % NC
    return np.column_stack([xyxy[:, anchor].T, kept.ravel()[flat], label]).astype(np.float32)


class v10Detect(torch.nn.Module):  # the class name topk_first_head looks for
    """A head with Ultralytics' interface; ``forward`` decodes every anchor (the stock path)."""

    max_det = 20
    export = False

    def __init__(self, break_ranking: bool = False):
        super().__init__()
        self.nc, self.reg_max = NC, REG_MAX
        self.stride = torch.tensor(STRIDES)
        self.one2one_cv2 = torch.nn.ModuleList(torch.nn.Conv2d(3, 4 * REG_MAX, 1) for _ in STRIDES)
        self.one2one_cv3 = torch.nn.ModuleList(torch.nn.Conv2d(3, NC, 1) for _ in STRIDES)
        self.dfl = DFL()
        self.break_ranking = break_ranking

    @property
    def end2end(self):
        return getattr(self, "_end2end", False)

    @property
    def one2one(self):
        return {"box_head": self.one2one_cv2, "cls_head": self.one2one_cv3}

    def forward_head(self, x, box_head, cls_head):
        boxes = torch.cat([box_head[i](f).flatten(2) for i, f in enumerate(x)], -1)
        scores = torch.cat([cls_head[i](f).flatten(2) for i, f in enumerate(x)], -1)
        return {"boxes": boxes, "scores": scores, "feats": x}

    def forward(self, x):
        p = self.forward_head(x, **self.one2one)
        logits = p["scores"] * (-1.0 if self.break_ranking else 1.0)
        y = reference_decode(
            p["boxes"][0].detach().numpy(), logits[0].detach().numpy(), self.max_det
        )
        y = torch.from_numpy(y)[None]
        return y if self.export else (y, p)


class Net(torch.nn.Module):
    """``model.model`` of an Ultralytics YOLO: a module list whose last entry is the head."""

    def __init__(self, head):
        super().__init__()
        self.model = torch.nn.ModuleList([head])

    def forward(self, images):
        feats = [torch.nn.functional.avg_pool2d(images, int(s)) for s in STRIDES]
        return self.model[-1](feats)


class Model:  # what Ultralytics' YOLO object offers: the network as .model
    def __init__(self, head):
        self.model = Net(head).eval()


def images(count: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    return [rng.uniform(0, 1, (1, 3, IMGSZ, IMGSZ)).astype(np.float32) for _ in range(count)]


def test_topk_first_forward_keeps_every_detection_of_the_full_decode(export_yolo):
    head = v10Detect().eval()
    head._end2end = True
    for x in images():
        feats = [torch.nn.functional.avg_pool2d(torch.from_numpy(x), int(s)) for s in STRIDES]
        with torch.no_grad():
            full = head(feats)[0][0].numpy()
            fast, raw = export_yolo._topk_first_forward(head, feats)
        fast = fast[0].numpy()
        assert fast.shape == (v10Detect.max_det, 6)
        # Random logits have no ties: the same rows, in the same order.
        np.testing.assert_allclose(fast, full, rtol=0, atol=1e-4)
        assert set(raw) == {"boxes", "scores", "feats"}


def test_topk_first_forward_leaves_the_one_to_many_path_to_ultralytics(export_yolo):
    head = v10Detect().eval()  # end2end False: e.g. the LiteRT INT8 export's one-to-many head
    feats = [torch.zeros(1, 3, int(IMGSZ // s), int(IMGSZ // s)) for s in STRIDES]
    with torch.no_grad():
        got = export_yolo._topk_first_forward(head, feats)[0]
    np.testing.assert_array_equal(got.numpy(), head(feats)[0].numpy())


def test_head_is_replaced_only_while_exporting_and_only_when_it_matches(export_yolo, caplog):
    model = Model(v10Detect())
    head = model.model.model[-1]
    with export_yolo.topk_first_head(model, images()) as replaced:
        assert replaced
        assert head.forward.__func__ is export_yolo._topk_first_forward
        assert not head.end2end  # the check's own setting is undone; the exporter sets it
    assert "forward" not in head.__dict__  # Ultralytics' forward is back

    broken = Model(v10Detect(break_ranking=True))  # a "version" whose head ranks otherwise
    with caplog.at_level(logging.WARNING, logger="export_yolo"):
        with export_yolo.topk_first_head(broken, images()) as replaced:
            assert not replaced
            assert "forward" not in broken.model.model[-1].__dict__
    assert "does not match" in caplog.text


def test_same_detections_ignores_order_and_ties_at_the_cut_only(export_yolo):
    rng = np.random.default_rng(3)
    ref = np.column_stack([rng.uniform(0, 600, (6, 4)), [0.9, 0.8, 0.7, 0.6, 0.5, 0.5], range(6)])
    assert export_yolo._same_detections(ref, ref[::-1].copy())
    tie = ref.copy()
    tie[5, :4] += 50  # another anchor with the cut-off score: either may make the cut
    assert export_yolo._same_detections(ref, tie)
    moved = ref.copy()
    moved[0, 0] += 1.0  # a kept detection's box moved by a pixel
    assert not export_yolo._same_detections(ref, moved)
    rescored = ref.copy()
    rescored[1, 4] = 0.85
    assert not export_yolo._same_detections(ref, rescored)
