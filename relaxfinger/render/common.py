"""What the report, the sweep's folder and the comparison's folder share: the muscles'
colours, numbers as text, Markdown tables, the Markdown and the self-contained HTML of a
list of sections, the package versions of a manifest, and the staged output folder.

A document is a list of sections ``(title, lines)``; the lines are Markdown (paragraphs,
``| … |`` tables, ``- `` lists and ``![alt](file.png)`` figures), and the HTML is rendered
from the same lines with the figures embedded, so the two never disagree.
"""

from __future__ import annotations

import base64
import contextlib
import html
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path

from ..io.stops import entered, unbroken
from ..results import format_number, json_text
from .style import COLORS  # noqa: F401  (the one colour per muscle, re-exported)

#: How a report's tables show a number that is missing (no answer, not finite).
DASH = "\u2013"


def fmt(v, digits: int | None = 4, missing: str = DASH) -> str:
    """A number as a report's tables write it: :func:`relaxfinger.results.format_number`
    with a dash for a missing value."""
    return format_number(v, digits, missing)

Section = tuple[str, list[str]]


def figure_caption(number: int, files: Mapping[str, str], text: str, alt: str | None = None) -> list[str]:
    """The Markdown lines of a figure: the PNG (``alt`` its alternative text, by default
    "Figure N"), then its caption (``Figure N.``) with the vector graphics (SVG, PDF) for
    print."""
    return [f"![{alt or f'Figure {number}'}]({files['png']})", "",
            f"*Figure {number}. {text}* Vector graphics: [SVG]({files['svg']}), [PDF]({files['pdf']})."]


def markdown_table(header: Sequence[str], rows: Iterable[Sequence]) -> list[str]:
    """The Markdown lines of a table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def manifest_versions() -> dict[str, str]:
    """The versions of Python and of the packages a manifest records (those of a
    result's ``environment``, :func:`relaxfinger.results.package_versions`)."""
    import platform

    from ..results import package_versions

    return {"python": platform.python_version(), **package_versions()}


def markdown(sections: list[Section], manifest_doc: dict, title: str) -> str:
    """The Markdown of ``sections``, the manifest last."""
    out = [f"# {title}", ""]
    for heading, lines in sections:
        out += [f"## {heading}", "", *lines, ""]
    out += ["## Reproducibility manifest", "", "```json", json_text(manifest_doc), "```", ""]
    return "\n".join(out)


def _inline(text: str) -> str:
    """Markdown emphasis, code and links of one line, as HTML (the text is escaped first).
    A ``*`` inside a word (``N*mm``) is no emphasis."""
    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", t)
    t = re.sub(r"(?<![\w*])\*(?=\S)(.+?)(?<=\S)\*(?![\w*])", r"<em>\1</em>", t)
    t = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', t)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", t)


def _html_table(lines: list[str], i: int) -> tuple[str, int]:
    """The HTML of the Markdown table starting at ``lines[i]``, and the line after it."""
    rows = []
    while i < len(lines) and lines[i].startswith("|"):
        if not lines[i].startswith("|---"):
            rows.append([c.strip() for c in lines[i].strip("|").split("|")])
        i += 1
    head = "".join(f"<th>{_inline(c)}</th>" for c in rows[0])
    cells = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in rows[1:])
    return f"<table><thead><tr>{head}</tr></thead><tbody>{cells}</tbody></table>", i


def _html_list(lines: list[str], i: int) -> tuple[str, int]:
    """The HTML of the Markdown list starting at ``lines[i]``, and the line after it."""
    items = []
    while i < len(lines) and lines[i].startswith("- "):
        items.append(f"<li>{_inline(lines[i][2:])}</li>")
        i += 1
    return "<ul>" + "".join(items) + "</ul>", i


def _html_lines(lines: list[str], folder: Path) -> list[str]:
    """The HTML of one section's Markdown lines, figures read from ``folder`` and embedded."""
    body = []
    i = 0
    while i < len(lines):
        line = lines[i]
        m = re.fullmatch(r"!\[(.*?)\]\((.*?)\)", line)
        if m:
            data = base64.b64encode((folder / m.group(2)).read_bytes()).decode("ascii")
            body.append(f'<img alt="{html.escape(m.group(1))}" src="data:image/png;base64,{data}">')
        elif line.startswith("| "):
            part, i = _html_table(lines, i)
            body.append(part)
            continue
        elif line.startswith("- "):
            part, i = _html_list(lines, i)
            body.append(part)
            continue
        elif line:
            body.append(f"<p>{_inline(line)}</p>")
        i += 1
    return body


_STYLE = ("body{font-family:sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222}"
          "img{max-width:100%}table{border-collapse:collapse;margin:0.5em 0}"
          "td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}"
          "pre{background:#f6f6f6;padding:1em;overflow:auto}")

# After loading, the page marks on <body> how many images it has and how many failed to
# load, and how many script errors occurred (a browser test reads them; a reader sees a
# note if a figure is missing).
_CHECK = ("<script>(function(){var errors=0;window.addEventListener('error',function(){errors++;},true);"
          "window.addEventListener('load',function(){var im=[].slice.call(document.images);"
          "var bad=im.filter(function(i){return !(i.complete&&i.naturalWidth>0);});"
          "document.body.dataset.images=im.length;document.body.dataset.broken=bad.length;"
          "document.body.dataset.errors=errors;bad.forEach(function(i){var p=document.createElement('p');"
          "p.textContent='(figure '+i.alt+' did not load)';i.after(p);});});})();</script>")


def html_page(sections: list[Section], folder: Path, manifest_doc: dict, title: str) -> str:
    """A self-contained HTML page of ``sections`` (figures from ``folder`` embedded), the
    manifest last."""
    body = []
    for heading, lines in sections:
        body.append(f"<h2>{html.escape(heading)}</h2>")
        body += _html_lines(lines, folder)
    body.append("<h2>Reproducibility manifest</h2>")
    body.append(f"<pre>{html.escape(json_text(manifest_doc))}</pre>")
    title = html.escape(title)
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>"
            f"<style>{_STYLE}</style>{_CHECK}</head><body><h1>{title}</h1>\n" + "\n".join(body) + "\n</body></html>\n")


@contextlib.contextmanager
def staged_folder(out_dir, prefix: str = ".relaxfinger-report-") -> Iterator[Path]:
    """A temporary folder beside ``out_dir`` whose files are moved into ``out_dir``
    (created; files of the same names replaced, a symlink's target in its place) when
    the block ends without an error, so that a failed or stopped run leaves nothing
    half-written (a stop signal during the move takes effect after it:
    :func:`relaxfinger.io.stops.unbroken`)."""
    out_dir = Path(out_dir)
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.ExitStack() as stack:
            folder = Path(entered(stack, lambda: tempfile.TemporaryDirectory(dir=out_dir.parent, prefix=prefix)))
            yield folder
            with unbroken():  # a signal now would leave some files new and some old
                out_dir.mkdir(exist_ok=True)
                for f in sorted(folder.iterdir()):
                    dest = out_dir / f.name
                    shutil.move(str(f), os.path.realpath(dest) if dest.is_symlink() else str(dest))
    except OSError as exc:
        if prefix not in str(exc.filename or "") and exc.filename not in (str(out_dir), str(out_dir.parent)):
            raise
        # Name the user's folder, not the hidden one beside it.
        raise OSError(exc.errno, f"cannot write the folder ({exc.strerror or exc})", str(out_dir)) from None
