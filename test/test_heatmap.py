"""Forest heat maps: the paper's definition on the cell grid, a peak on the planted region, pixel
upsampling into the backbone's box, overlays and PNG files, and the error messages."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from viewsel_ros.errors import ConfigError, DataError, ImageError
from viewsel_ros.learn.forest import DiscriminativeForest
from viewsel_ros.runtime.forest import integral_maps
from viewsel_ros.vision.overlay import backbone_box, overlay, upsample, write_png

BLOCK = (2, 4, 4, 6)  # planted cells: rows 2-3, columns 4-5


def planted(m: int, seed: int, C: int = 16, S: int = 7) -> tuple[np.ndarray, np.ndarray]:
    r = np.random.default_rng(seed)
    y = np.array(["fail", "ok"])[np.arange(m) % 2]
    r.shuffle(y)
    X = r.random((m, C, S, S)).astype(np.float32)
    r0, r1, c0, c1 = BLOCK
    X[y == "ok", :4, r0:r1, c0:c1] += 0.8
    return X, y


@pytest.fixture(scope="module")
def fitted() -> tuple[DiscriminativeForest, np.ndarray, np.ndarray]:
    X, y = planted(60, 0)
    Xt, yt = planted(20, 1)
    return DiscriminativeForest(n_estimators=40, random_state=0).fit(X, y), Xt, yt


def test_heatmap_peaks_on_the_planted_region(fitted) -> None:
    forest, Xt, yt = fitted
    r0, r1, c0, c1 = BLOCK
    H = forest.heatmap(Xt)
    assert H.shape == (20, 7, 7) and (H >= 0).all()
    for h in H:
        r, c = np.unravel_index(np.argmax(h), h.shape)
        assert r0 <= r < r1 and c0 <= c < c1, np.round(h, 1)
        inside = h[r0:r1, c0:c1].mean()
        assert inside > 1.5 * np.delete(h.ravel(), [7 * i + j for i in range(r0, r1) for j in range(c0, c1)]).mean()
    # one image gives one map; either class can be asked for
    np.testing.assert_array_equal(forest.heatmap(Xt[0]), H[0])
    assert forest.heatmap(Xt[0], "fail").shape == (7, 7)


def test_heatmap_is_the_papers_sum(fitted) -> None:
    """Every cell = sum over trees and path splits covering it of the split's class probability."""
    forest, Xt, _ = fitted
    rt = forest.runtime_
    x = Xt[:1]
    nodes, dec = rt.decision_path(x)
    cls = "ok"
    k = int(np.flatnonzero(rt.classes_ == cls)[0])
    expected = np.zeros((7, 7))
    for t in range(rt.n_trees):
        for j in range(rt.max_depth):
            if np.isnan(dec[0, t, j]):
                break
            s = rt.split[nodes[0, t, j]]
            p = 1.0 / (1.0 + np.exp(-(rt.calib_a[s] * dec[0, t, j] + rt.calib_b[s])))
            w = p if rt.pos_group[s, k] else 1.0 - p
            a, b, c, d = rt.rect[s]
            expected[a:b, c:d] += w
    np.testing.assert_allclose(rt.heatmap(x[0], cls), expected, rtol=1e-9, atol=1e-9)
    assert integral_maps(x).shape == (1, 8, 8, 16)


def test_pixels_follow_the_box(fitted) -> None:
    forest, Xt, _ = fitted
    cells = forest.heatmap(Xt[0])

    class FakeCrop:  # the crop_box contract of viewsel_ros.vision.backbone.Backbone
        def crop_box(self, h: int, w: int) -> tuple[int, int, int]:
            side = min(h, w) * 224 // 256
            return (h - side) // 2, (w - side) // 2, side

    box = backbone_box(FakeCrop(), 240, 320)
    assert box == (55, 15, 210, 210)
    pix = upsample(cells, (240, 320), box)
    assert pix.shape == (240, 320) and pix.dtype == np.float32
    assert (pix[:, :55] == 0).all() and (pix[:15] == 0).all() and (pix[:, 265:] == 0).all()
    # nearest: every pixel carries its cell's weight; the planted cells land at their pixel boxes
    x, y, w, h = box
    r0, r1, c0, c1 = BLOCK
    np.testing.assert_allclose(pix[y + (r0 * h) // 7, x + (c0 * w) // 7], cells[r0, c0])
    peak = np.unravel_index(np.argmax(pix), pix.shape)
    assert y + r0 * h / 7 - 1 <= peak[0] < y + r1 * h / 7 and x + c0 * w / 7 - 1 <= peak[1] < x + c1 * w / 7
    smooth = upsample(cells, (240, 320), box, interpolation="linear")
    assert abs(float(smooth.max()) - float(cells.max())) < 0.25 * float(cells.max())


def test_overlay_and_png(fitted, tmp_path) -> None:
    forest, Xt, _ = fitted
    cells = forest.heatmap(Xt[0])
    img = np.full((240, 320, 3), 90, np.uint8)
    box = (55, 15, 210, 210)
    out = overlay(img, cells, box=box, alpha=0.5)
    assert out.shape == img.shape and out.dtype == np.uint8 and out.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(out[:, :55], img[:, :55])  # outside the box: untouched
    assert (out[15:225, 55:265] != 90).any()
    # the hottest cell is red-ish (jet's top), the coldest blue-ish
    x, y, w, h = box
    r, c = np.unravel_index(np.argmax(cells), cells.shape)
    hot = out[y + int((r + 0.5) * h / 7), x + int((c + 0.5) * w / 7)].astype(int)
    assert hot[0] > hot[2]
    assert (overlay(img, cells, box=box, alpha=0.0) == img).all()
    path = write_png(tmp_path / "sub" / "view_00.png", overlay(img, cells, box=box))
    back = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(back, out)
    same = overlay(img, upsample(cells, img.shape, box), alpha=0.5)  # a pixel map gives the same picture
    np.testing.assert_array_equal(same[y:y + h, x:x + w], out[y:y + h, x:x + w])


def test_bad_input(tmp_path) -> None:
    img = np.zeros((40, 50, 3), np.uint8)
    with pytest.raises(DataError, match="must be 2-D"):
        upsample(np.zeros((2, 7, 7)), (40, 50))
    with pytest.raises(DataError, match="NaN"):
        upsample(np.full((7, 7), np.nan), (40, 50))
    with pytest.raises(ConfigError, match=r"box \(x, y, w, h\) = \(10, 0, 45, 40\) is not inside the 50x40 image"):
        upsample(np.ones((7, 7)), (40, 50), (10, 0, 45, 40))
    with pytest.raises(ConfigError, match="unknown interpolation 'cubic'"):
        upsample(np.ones((7, 7)), (40, 50), interpolation="cubic")
    with pytest.raises(ImageError, match="expected a uint8"):
        overlay(img.astype(np.float32), np.ones((7, 7)))
    with pytest.raises(ConfigError, match="unknown colormap 'rainbow'"):
        overlay(img, np.ones((7, 7)), colormap="rainbow")
    with pytest.raises(ConfigError, match="alpha"):
        overlay(img, np.ones((7, 7)), alpha=2.0)
    with pytest.raises(DataError, match="does not fit"):
        overlay(img, np.ones((60, 7)))
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="cannot write the PNG"):
        write_png(tmp_path / "file" / "a.png", img)
