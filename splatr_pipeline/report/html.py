"""A small, dependency-light HTML report model: sections of text, image rows and tables.

The output is one self-contained file: images are PNG data URIs, styles are inline in one
``<style>`` element, nothing is loaded from elsewhere (no external ``src``/``href``), and the
document parses without errors under a strict HTML5 parser (html5lib).
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0;
background:#f6f7f9;color:#1d232b}
header{background:#1d232b;color:#fff;padding:18px 28px}
header h1{margin:0;font-size:22px}header p{margin:4px 0 0;color:#b9c2cc;font-size:13px}
main{padding:8px 28px 40px;max-width:1400px}
section{background:#fff;border:1px solid #e1e5ea;border-radius:8px;margin:18px 0;padding:14px 18px}
h2{font-size:17px;margin:0 0 8px}p.note{color:#56606b;font-size:13px;margin:4px 0 10px}
.row{display:flex;flex-wrap:wrap;gap:10px}
figure{margin:0;text-align:center}
figure img{display:block;border:1px solid #d5dbe1;border-radius:4px;image-rendering:pixelated}
figcaption{font-size:11px;color:#56606b;margin-top:3px;max-width:230px}
table{border-collapse:collapse;font-size:12px;margin:6px 0}
th,td{border:1px solid #e1e5ea;padding:3px 8px;text-align:left}
th{background:#f0f2f5}td.num{text-align:right;font-variant-numeric:tabular-nums}
.ok{color:#1a7f37}.bad{color:#cf222e}
.cards{display:flex;flex-wrap:wrap;gap:10px}
.card{border:1px solid #e1e5ea;border-radius:6px;padding:8px 14px;min-width:120px}
.card b{display:block;font-size:20px}.card span{font-size:11px;color:#56606b}
"""


def png_bytes(image: np.ndarray) -> bytes:
    """Encode an image (uint8 HxW, HxWx3 or HxWx4; float in [0, 1] also accepted) as PNG."""
    from PIL import Image

    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        arr = (np.clip(arr.astype(np.float64), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def png_data_uri(image: np.ndarray) -> str:
    """``data:image/png;base64,...`` for an image array."""
    return "data:image/png;base64," + base64.b64encode(png_bytes(image)).decode("ascii")


@dataclass
class Figure:
    """One image with a caption; ``width`` is the displayed width in CSS pixels."""

    image: np.ndarray
    caption: str = ""
    width: int = 200


@dataclass
class Text:
    text: str
    css_class: str = "note"


@dataclass
class ImageRow:
    figures: list[Figure]


@dataclass
class Table:
    headers: Sequence[str]
    rows: Sequence[Sequence[object]]
    #: per row an optional CSS class ("ok"/"bad"), e.g. for success/failure
    row_classes: Sequence[str | None] | None = None


@dataclass
class Cards:
    """Big-number cards: (label, value) pairs."""

    items: Sequence[tuple[str, str]]


Block = Text | ImageRow | Table | Cards


@dataclass
class Section:
    title: str
    blocks: list[Block] = field(default_factory=list)
    anchor: str | None = None


@dataclass
class Report:
    title: str
    subtitle: str = ""
    sections: list[Section] = field(default_factory=list)

    def section(self, title: str, *blocks: Block) -> Section:
        s = Section(title, list(blocks))
        self.sections.append(s)
        return s

    def to_html(self) -> str:
        return render_report(self)

    def write(self, path: str | Path) -> Path:
        """Write the report atomically (temp file + rename) and return its path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.to_html(), encoding="utf-8")
        tmp.replace(path)
        return path


def _esc(value: object) -> str:
    return html.escape(str(value), quote=True)


def _cell(value: object) -> str:
    if isinstance(value, bool):
        return f"<td>{'yes' if value else 'no'}</td>"
    if isinstance(value, (int, np.integer)):
        return f'<td class="num">{int(value)}</td>'
    if isinstance(value, (float, np.floating)):
        return f'<td class="num">{float(value):.3f}</td>'
    return f"<td>{_esc(value)}</td>"


def _render_block(block: Block) -> str:
    if isinstance(block, Text):
        return f'<p class="{_esc(block.css_class)}">{_esc(block.text)}</p>'
    if isinstance(block, ImageRow):
        figs = []
        for f in block.figures:
            h, w = np.asarray(f.image).shape[:2]
            height = max(1, round(f.width * h / max(w, 1)))
            figs.append(
                f'<figure><img src="{png_data_uri(f.image)}" width="{f.width}" '
                f'height="{height}" alt="{_esc(f.caption)}">'
                f"<figcaption>{_esc(f.caption)}</figcaption></figure>"
            )
        return '<div class="row">' + "".join(figs) + "</div>"
    if isinstance(block, Table):
        head = "".join(f"<th>{_esc(h)}</th>" for h in block.headers)
        body = []
        for i, row in enumerate(block.rows):
            cls = block.row_classes[i] if block.row_classes is not None else None
            attr = f' class="{_esc(cls)}"' if cls else ""
            body.append(f"<tr{attr}>" + "".join(_cell(v) for v in row) + "</tr>")
        return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
    if isinstance(block, Cards):
        cards = "".join(
            f'<div class="card"><b>{_esc(v)}</b><span>{_esc(k)}</span></div>'
            for k, v in block.items
        )
        return f'<div class="cards">{cards}</div>'
    raise TypeError(f"unknown report block {type(block).__name__}")


def render_report(report: Report) -> str:
    """The whole document as a string (valid HTML5, self-contained)."""
    nav = " · ".join(f'<a href="#s{i}">{_esc(s.title)}</a>' for i, s in enumerate(report.sections))
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_esc(report.title)}</title><style>{_CSS}</style></head><body>",
        f"<header><h1>{_esc(report.title)}</h1><p>{_esc(report.subtitle)}</p></header><main>",
        f'<p class="note">{nav}</p>' if nav else "",
    ]
    for i, s in enumerate(report.sections):
        parts.append(f'<section id="s{i}"><h2>{_esc(s.title)}</h2>')
        parts.extend(_render_block(b) for b in s.blocks)
        parts.append("</section>")
    parts.append("</main></body></html>")
    return "\n".join(parts)
