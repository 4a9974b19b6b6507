"""A self-contained ``report.html``: figures embedded as data URIs, numbers as tables."""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Figure", "Section", "write_report"]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;
max-width:1100px;color:#1d2330;background:#fafbfc;line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em}h2{margin-top:1.8em;border-bottom:1px solid #dde;
padding-bottom:.2em}.ok{color:#137333;font-weight:600}.fail{color:#b3261e;font-weight:600}
table{border-collapse:collapse;margin:.6em 0}td,th{border:1px solid #dde;padding:.25em .7em;
text-align:left;font-variant-numeric:tabular-nums}th{background:#eef1f6}
figure{display:inline-block;margin:.6em 1em .6em 0;vertical-align:top}
figure img{max-width:520px;border:1px solid #ccd;display:block}
figcaption{font-size:.9em;color:#445;max-width:520px}
pre{background:#f0f2f5;padding:.8em;overflow:auto;font-size:.85em}
"""


@dataclass(frozen=True)
class Figure:
    path: Path
    caption: str


@dataclass(frozen=True)
class Section:
    title: str
    success: bool | None = None
    summary: str = ""
    rows: Sequence[tuple[str, str]] = field(default_factory=tuple)
    figures: Sequence[Figure] = field(default_factory=tuple)


def _img(fig: Figure) -> str:
    data = base64.b64encode(fig.path.read_bytes()).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(fig.caption)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(fig.caption)}</figcaption></figure>"
    )


def write_report(
    path: Path, *, title: str, intro: str, sections: Sequence[Section], metrics: Mapping[str, Any]
) -> None:
    """Write one HTML file that needs nothing else to be read."""
    parts = [
        "<!doctype html><html lang=en><meta charset=utf-8>",
        f"<title>{html.escape(title)}</title><style>{_CSS}</style>",
        f"<h1>{html.escape(title)}</h1><p>{html.escape(intro)}</p>",
    ]
    for s in sections:
        badge = ""
        if s.success is not None:
            badge = (
                ' <span class="ok">success</span>'
                if s.success
                else ' <span class="fail">failed</span>'
            )
        parts.append(f"<h2>{html.escape(s.title)}{badge}</h2>")
        if s.summary:
            parts.append(f"<p>{html.escape(s.summary)}</p>")
        if s.rows:
            parts.append("<table>")
            parts += [
                f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in s.rows
            ]
            parts.append("</table>")
        parts += [_img(f) for f in s.figures if f.path.is_file()]
    parts.append("<h2>metrics.json</h2><pre>")
    parts.append(html.escape(json.dumps(metrics, indent=2)))
    parts.append("</pre></html>")
    path.write_text("\n".join(parts))
