"""``visrep report --html DIR``: one self-contained page, readable with no network.

Images are inlined as base64 PNG, the style is inline, there is no script; evaluation videos (mp4) are
linked relatively from the page, so keep the run dirs beside it. Sections: learning curves (mean ± std
over seeds, external curves beside), every table the report wrote (final returns, the study tables other
flags add: CarRacing best agent, imitation Table 1, ...), the rliable statistics and their figures, then
each run's own figures (snapshot strips, pretraining losses, analyses) and its newest evaluation video.
"""

from __future__ import annotations

import base64
import html
import os
from pathlib import Path
from typing import Any

RUN_FIGURES = ("snapshots.png", "loss.png", "reconstructions.png", "adjacent.png", "tsne.png", "nearest.png")
STYLE = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;font-size:13px}
th{background:#eee}img{max-width:100%;margin:0.5em 0}h2{border-bottom:1px solid #ccc}
.run{margin:1em 0}.muted{color:#777;font-size:13px}"""


def stats_and_html(runs: list[Path], args: Any, groups: dict) -> str:
    """What ``visrep report --stats / --html`` adds: results.csv (the schema), the statistics, the page.
    Returns the markdown it adds to the printed report."""
    from visrep.analysis import results, stats

    rows = results.read_runs(runs, args.metric)
    for path in args.external:
        rows = results.add_external(rows, path)
    results.write_rows(rows, args.out / "results.csv")
    text, computed = "", None
    try:
        computed = stats.compute(rows, reps=args.reps)
    except (ImportError, ValueError) as err:  # no rliable, or no task shared by every method
        if args.stats:
            raise
        text = f"\n(no statistics on the page: {err})\n"
    if computed is not None:
        text = "\n" + stats.markdown(computed)
        (args.out / "stats.md").write_text(stats.markdown(computed))
        stats.write(computed, args.out)
    if args.html:
        page = write_page(args.out, runs, Path(args.html), args.title or "visrep report")
        text += f"\nwrote {page}\n"
    return text


def write_page(report_dir: Path, runs: list[Path], out: Path, title: str) -> Path:
    """``out/index.html`` from the report folder's PNG + markdown files and the runs' own figures."""
    out.mkdir(parents=True, exist_ok=True)
    report_dir = Path(report_dir)
    parts = [f"<h1>{html.escape(title)}</h1>", f"<p class=muted>{len(runs)} run dirs</p>"]
    parts += ["<h2>Learning curves</h2>", image(report_dir / "curves.png")]
    tables = sorted(report_dir.glob("*.md"), key=lambda p: (p.name != "final_returns.md", p.name == "stats.md", p.name))
    for path in tables:
        parts += [f"<h2>{html.escape(path.stem.replace('_', ' '))}</h2>", markdown_to_html(path.read_text())]
    figures = [p for p in sorted(report_dir.glob("*.png")) if p.name != "curves.png"]
    if figures:
        parts.append("<h2>Figures</h2>")
        parts += [f"<h3>{html.escape(p.stem.replace('_', ' '))}</h3>{image(p)}" for p in figures]
    parts.append(runs_section(runs, out))
    body = "\n".join(parts)
    page = out / "index.html"
    page.write_text(f"<!doctype html>\n<html lang=en><head><meta charset=utf-8><title>{html.escape(title)}</title>"
                    f"<style>{STYLE}</style></head><body>\n{body}\n</body></html>\n")
    return page


def runs_section(runs: list[Path], out: Path) -> str:
    parts = []
    for run in runs:
        figures = [run / name for name in RUN_FIGURES if (run / name).is_file()]
        videos = sorted((run / "videos").glob("*.mp4")) if (run / "videos").is_dir() else []
        if not figures and not videos:
            continue
        parts.append(f"<div class=run><h3>{html.escape(str(run))}</h3>")
        parts += [image(p) for p in figures]
        if videos:  # videos stay files: linked relatively, played by the browser
            src = html.escape(os.path.relpath(videos[-1].resolve(), out.resolve()))
            parts.append(f"<video controls width=320 src=\"{src}\"></video>"
                         f"<p class=muted>{html.escape(videos[-1].name)}</p>")
        parts.append("</div>")
    return ("<h2>Runs</h2>\n" + "\n".join(parts)) if parts else ""


def image(path: Path) -> str:
    """An ``<img>`` with the PNG inlined as base64 (no file or network fetch when the page opens)."""
    if not Path(path).is_file():
        return f"<p class=muted>({html.escape(Path(path).name)} missing)</p>"
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f"<img alt=\"{html.escape(Path(path).stem)}\" src=\"data:image/png;base64,{data}\">"


def markdown_to_html(text: str) -> str:
    """Pipe tables become ``<table>``s; other non-empty lines become paragraphs (all text escaped)."""
    parts, table = [], []
    for line in [*text.splitlines(), ""]:
        if line.strip().startswith("|"):
            table.append([cell.strip() for cell in line.strip().strip("|").split("|")])
            continue
        if table:
            parts.append(_table(table))
            table = []
        if line.strip():
            parts.append(f"<p>{html.escape(line.strip())}</p>")
    return "\n".join(parts)


def _table(rows: list[list[str]]) -> str:
    body = [r for r in rows[1:] if not all(set(c) <= set("-: ") for c in r)]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in rows[0])
    cells = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in body)
    return f"<table><tr>{head}</tr>{cells}</table>"
