"""The HTML report: valid HTML5 under a strict parser, and self-contained (no external refs)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from splatr_pipeline.report import draw
from splatr_pipeline.report.html import Cards, Figure, ImageRow, Report, Table, Text


def assert_valid_self_contained(doc: str) -> None:
    """Strict html5lib parse (raises on any parse error) and no external src/href."""
    html5lib = pytest.importorskip("html5lib")
    parser = html5lib.HTMLParser(strict=True)
    parser.parse(doc)
    assert not parser.errors
    srcs = re.findall(r'\ssrc="([^"]*)"', doc)
    hrefs = re.findall(r'\shref="([^"]*)"', doc)
    assert all(s.startswith("data:image/png;base64,") for s in srcs), srcs[:3]
    assert all(h.startswith("#") for h in hrefs), hrefs[:3]
    assert "<link" not in doc and "<script" not in doc and "url(" not in doc


def _report() -> Report:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (32, 48, 3), dtype=np.uint8)
    mask = np.zeros((32, 48), bool)
    mask[5:20, 10:30] = True
    over = draw.overlay_mask(img, mask, (230, 25, 75))
    draw.draw_box(over, (0.2, 0.15, 0.6, 0.6), (0, 130, 200))
    draw.draw_marker(over, (0.5, 0.5), (0, 0, 0))
    depth = draw.colorize(rng.random((32, 48)).astype(np.float32))
    rep = Report('splatr · <test> & "quotes"', "sub & title")
    rep.section("Metrics", Cards([("%FixedStrict", "50.0 %"), ("Success", "no")]))
    rep.section(
        "Images",
        Text("a <b>not bold</b> note"),
        ImageRow([Figure(img, "raw"), Figure(over, "overlay <mask>"), Figure(depth, "depth")]),
    )
    rep.section(
        "Table",
        Table(["a", "b", "c", "d"], [[1, 0.5, "x<y", True], [2, 1.25, "z", False]], ["ok", "bad"]),
    )
    return rep


def test_report_is_valid_html_and_self_contained(tmp_path):
    rep = _report()
    path = rep.write(tmp_path / "r.html")
    doc = path.read_text(encoding="utf-8")
    assert_valid_self_contained(doc)
    # content escaped, not interpreted
    assert "&lt;b&gt;not bold&lt;/b&gt;" in doc and "<b>not" not in doc
    assert doc.count("data:image/png;base64,") == 3
    assert 'class="bad"' in doc and "1.250" in doc


def test_strict_checker_rejects_broken_html():
    html5lib = pytest.importorskip("html5lib")
    with pytest.raises(html5lib.html5parser.ParseError):
        html5lib.HTMLParser(strict=True).parse("<!DOCTYPE html><html><body><p><div></span>")


def test_png_round_trip():
    from io import BytesIO

    from PIL import Image

    from splatr_pipeline.report.html import png_bytes

    img = np.arange(6 * 5 * 3, dtype=np.uint8).reshape(6, 5, 3)
    back = np.asarray(Image.open(BytesIO(png_bytes(img))))
    np.testing.assert_array_equal(back, img)
    f = np.linspace(0, 1, 20).reshape(4, 5)
    assert np.asarray(Image.open(BytesIO(png_bytes(f)))).shape == (4, 5)


def test_draw_helpers_shapes_and_bounds():
    img = np.zeros((10, 10, 3), np.uint8)
    draw.draw_box(img, (0.0, 0.0, 1.0, 1.0), (255, 0, 0), thickness=1)
    assert img[0, 5, 0] == 255 and img[9, 5, 0] == 255 and img[5, 5, 0] == 0
    draw.draw_marker(img, (2.0, 2.0), (0, 255, 0))  # outside: no-op
    assert img[..., 1].max() == 0
    both = draw.hstack([img, np.zeros((5, 5), np.uint8)])
    assert both.shape == (10, 10 + 4 + 10, 3)
    c = draw.colorize(np.array([[0.0, np.nan], [1.0, 2.0]]))
    assert c.shape == (2, 2, 3) and (c[0, 1] == 0).all()
