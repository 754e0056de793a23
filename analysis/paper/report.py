"""A small report document: headings, paragraphs, tables and figures, rendered to Markdown and HTML.

One structure, two renderings: ``report.md`` links the figures, ``report.html`` embeds them
(base64 PNG), so the HTML file can be sent on its own.
"""
from __future__ import annotations

import base64
import html
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

__all__ = ["Report", "fmt"]


def fmt(value: Any, digits: int = 1) -> str:
    """A table cell: numbers with ``digits`` decimals, None/NaN as an en dash."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        x = float(value)
        if not math.isfinite(x):
            return "–"
        if abs(x) >= 1e4 or (x != 0 and abs(x) < 10 ** -digits):
            return f"{x:.3e}"
        return f"{x:.{digits}f}"
    return str(value)


@dataclass
class Report:
    """An ordered list of blocks; ``root`` is the folder the Markdown links its figures from.

    A figure's path is a path as the caller has it (absolute, or relative to the working directory).
    """

    title: str
    root: Path
    blocks: list[tuple] = field(default_factory=list)

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(("h", level, text))

    def paragraph(self, text: str) -> None:
        self.blocks.append(("p", text))

    def bullets(self, items: Sequence[str]) -> None:
        self.blocks.append(("ul", list(items)))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[Any]], digits: int = 1) -> None:
        self.blocks.append(("table", list(header), [[fmt(c, digits) for c in r] for r in rows]))

    def figure(self, path: str | Path | None, caption: str) -> None:
        if path is None:
            self.blocks.append(("p", f"*{caption}: not produced (see the messages above).*"))
            return
        self.blocks.append(("img", Path(path), caption))

    # ------------------------------------------------------------------ rendering
    def markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                out += ["#" * b[1] + " " + b[2], ""]
            elif kind == "p":
                out += [b[1], ""]
            elif kind == "ul":
                out += [f"- {item}" for item in b[1]] + [""]
            elif kind == "table":
                header, rows = b[1], b[2]
                out.append("| " + " | ".join(header) + " |")
                out.append("|" + "|".join("---" for _ in header) + "|")
                out += ["| " + " | ".join(r) + " |" for r in rows]
                out.append("")
            elif kind == "img":
                rel = self._rel(b[1])
                out += [f"![{b[2]}]({rel})", "", f"*{b[2]}*", ""]
        return "\n".join(out)

    def html(self) -> str:
        esc = html.escape
        out = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'>", f"<title>{esc(self.title)}</title>",
               "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4}"
               "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.2em .6em;"
               "text-align:right}th{background:#eee}img{max-width:100%}figcaption{font-style:italic}</style>",
               "</head><body>", f"<h1>{esc(self.title)}</h1>"]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                out.append(f"<h{b[1]}>{esc(b[2])}</h{b[1]}>")
            elif kind == "p":
                out.append(f"<p>{esc(b[1])}</p>")
            elif kind == "ul":
                out.append("<ul>" + "".join(f"<li>{esc(i)}</li>" for i in b[1]) + "</ul>")
            elif kind == "table":
                head = "".join(f"<th>{esc(h)}</th>" for h in b[1])
                body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in b[2])
                out.append(f"<table><tr>{head}</tr>{body}</table>")
            elif kind == "img":
                data = base64.b64encode(b[1].read_bytes()).decode("ascii")
                out.append(f"<figure><img src='data:image/png;base64,{data}' alt='{esc(b[2])}'>"
                           f"<figcaption>{esc(b[2])}</figcaption></figure>")
        out.append("</body></html>")
        return "\n".join(out)

    def write(self, folder: Path) -> tuple[Path, Path]:
        """Write ``report.md`` and ``report.html`` into ``folder``."""
        md, ht = folder / "report.md", folder / "report.html"
        md.write_text(self.markdown(), encoding="utf-8")
        ht.write_text(self.html(), encoding="utf-8")
        return md, ht

    def _rel(self, path: Path) -> str:
        try:
            return str(path.resolve().relative_to(self.root.resolve()))
        except ValueError:
            return str(path)
