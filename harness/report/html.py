"""A self-contained HTML report (one file; figures inline as base64 PNG, CSS inline, no
external ``src`` or ``href``)."""

from __future__ import annotations

import base64
import html
from typing import Any

import numpy as np

from harness.report.figures import (
    ablation_panel,
    fig2_panel,
    label,
    png_size_css,
    strategy_sort_key,
    transition_panel,
)
from harness.report.formats import DISPLAY, cell, header_lines
from harness.report.leaderboard import Leaderboard, LeaderboardRow
from harness.stats.comparisons import ABLATION_LABELS, ABLATION_ORDER

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em;color:#222;
max-width:1400px;overflow-wrap:anywhere}h1{font-size:1.7em;margin:.2em 0}
table{border-collapse:collapse;font-size:13px}th,td{border:1px solid #ccc;padding:3px 6px}
th{background:#f3f3f3}td.num{text-align:right}.disclaimer{background:#fff3cd;border:2px solid
#e0a800;padding:.8em;font-weight:bold;margin:1em 0}.meta{color:#555;font-size:13px}
img{max-width:100%;height:auto;display:block;margin:1em 0}
"""


def _img(png: bytes, alt: str) -> str:
    """An inline PNG at its natural CSS size (the figures are drawn to be legible unscaled)."""
    b64 = base64.b64encode(png).decode("ascii")
    w, h = png_size_css(png)
    return (f'<img alt="{html.escape(alt)}" width={w} height={h} '
            f'src="data:image/png;base64,{b64}">')


def _viewer_link(viewer_url: str | None, text: str, **params: str) -> str:
    """``text`` as a link into ``harness view`` (docs/web.md) when a viewer URL is given."""
    if viewer_url is None:
        return html.escape(text)
    from urllib.parse import urlencode

    href = viewer_url + ("#" + urlencode(params) if params else "")
    return f'<a href="{html.escape(href)}">{html.escape(text)}</a>'


def _table(lb: Leaderboard, rows: list[LeaderboardRow], viewer_url: str | None = None) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h, _ in DISPLAY)
    body = []
    for r in rows:
        tds = "".join(
            f'<td{"" if k == "agent" else " class=num"}>'
            + (_viewer_link(viewer_url, cell(r, k, lb.baseline), agent=r.agent) if k == "agent"
               else html.escape(cell(r, k, lb.baseline)))
            + "</td>"
            for _, k in DISPLAY
        )
        body.append(f"<tr>{tds}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _caption(lb: Leaderboard) -> str:
    return lb.dataset_line + (f" — {lb.disclaimer}" if lb.disclaimer else "")


def _marks(rows: list[LeaderboardRow]) -> dict[tuple[str, str], str]:
    """``(agent, metric) -> significance mark`` of the rows (Fig. 2's stars)."""
    marks: dict[tuple[str, str], str] = {}
    for r in rows:
        marks[(r.agent, "collision_probability")] = r.p_c_mark
        marks[(r.agent, "first_passage_probability")] = r.p_f_mark
    return marks


def _fig2_section(lb: Leaderboard, figures: bool, cap: str) -> list[str]:
    """Fig. 2 panels: per model, and the reference agents."""
    parts: list[str] = []
    if not (figures and lb.baseline in lb.scores):
        return parts
    # rows without scores (a skipped model: no key, no cassette) have no figure
    models = sorted({r.model for r in lb.rows if r.model is not None and r.agent in lb.scores})
    parts.append("<h2>Open-loop performance vs the human baseline (Fig. 2)</h2>")
    for model in models:
        agents = sorted((r for r in lb.rows if r.model == model and r.agent in lb.scores),
                        key=lambda r: strategy_sort_key(r.strategy))
        conds = [(lb.baseline, label(None, lb.baseline), lb.scores[lb.baseline])]
        conds += [(r.agent, label(r.strategy, r.agent), lb.scores[r.agent]) for r in agents]
        parts.append(_img(fig2_panel(model, conds, _marks(agents), cap),
                          f"Fig. 2 panel {model}"))
    refs = [r for r in lb.rows
            if r.model is None and r.agent != lb.baseline and r.agent in lb.scores]
    if refs:
        conds = [(lb.baseline, label(None, lb.baseline), lb.scores[lb.baseline])]
        conds += [(r.agent, r.agent, lb.scores[r.agent]) for r in refs]
        parts.append(_img(fig2_panel("reference agents", conds, _marks(refs), cap),
                          "reference agents"))
    return parts


def _ablation_section(lb: Leaderboard, figures: bool, cap: str) -> list[str]:
    """Fig. 5a panels and the ablation tests per model."""
    parts: list[str] = []
    if not lb.ablation:
        return parts
    parts.append("<h2>Ablation of the three principles (Fig. 5a)</h2>")
    for model, comps in lb.ablation.items():
        agents = {r.strategy: r for r in lb.rows if r.model == model}
        present = [s for s in ABLATION_ORDER if s in agents]
        if figures and len(present) >= 2:
            conds = [(s, ABLATION_LABELS[s], lb.scores[agents[s].agent]) for s in present]
            strat_of = {agents[s].agent: s for s in present}
            edges = [
                (ABLATION_LABELS[strat_of[c.reference]], ABLATION_LABELS[strat_of[c.condition]],
                 c.metric, c.stars + c.arrow)
                for c in comps
            ]
            parts.append(_img(ablation_panel(model, conds, edges, cap), f"Fig. 5a {model}"))
        trs = "".join(
            f"<tr><td>{html.escape(c.reference)} → {html.escape(c.condition)}</td>"
            f"<td>{html.escape(c.metric)}</td><td class=num>{c.diff:+.4f}</td>"
            f"<td class=num>{c.p_adjusted:.4g}</td>"
            f"<td class=num>{html.escape(c.stars + c.arrow)}</td><td class=num>{c.n}</td></tr>"
            for c in comps
        )
        parts.append(
            f"<h3>{html.escape(model)}</h3><table><thead><tr><th>left → right</th>"
            "<th>metric</th><th>Δ (right − left)</th><th>P</th><th>mark</th><th>n</th></tr>"
            f"</thead><tbody>{trs}</tbody></table>"
        )
    return parts


def _transitions_section(lb: Leaderboard, figures: bool, cap: str) -> list[str]:
    """Fig. S9: the human -> agent action correspondence."""
    parts: list[str] = []
    if not lb.transitions:
        return parts
    by_agent: dict[str, LeaderboardRow] = {r.agent: r for r in lb.rows}
    parts.append("<h2>Human → agent action correspondence (Fig. S9)</h2>")
    parts.append('<p class="meta">At each keyframe: the recorded human\'s decision (rows) '
                 "and the agent's decision in the same state (columns), row percentages; "
                 "under each column the agent's share of that action (Supp. Note 4).</p>")
    if lb.human_shares:
        hs = ", ".join(
            f"{k.capitalize()} {100 * v:.1f}%" for k, v in lb.human_shares.items()
            if v is not None and not np.isnan(v)
        )
        parts.append(f'<p class="meta">Human decisions at the keyframes (the balanced '
                     f"reference): {hs}</p>")
    groups: dict[str, list[tuple[str, Any]]] = {}
    for agent, tm in lb.transitions.items():
        r = by_agent.get(agent)
        key = r.model if r is not None and r.model is not None else "reference agents"
        lab = label(r.strategy, agent) if r is not None else agent
        groups.setdefault(key, []).append(
            (lab, tm, strategy_sort_key(r.strategy if r else None)))
    for key in sorted(groups):
        panels = sorted(groups[key], key=lambda t: t[2])
        if figures:
            parts.append(_img(
                transition_panel(key, [(lab, tm.proportions, tm.counts)
                                       for lab, tm, _ in panels], cap),
                f"Fig. S9 {key}"))
        else:
            for lab, tm, _ in panels:
                parts.append(f"<p>{html.escape(key)} {html.escape(lab)}: "
                             f"{html.escape(str(np.round(tm.proportions, 3).tolist()))}</p>")
    return parts


def to_html(lb: Leaderboard, sort: str | None = None, figures: bool = True,
            viewer_url: str | None = None) -> str:
    """Render the report.

    Sections: header (data set, disclaimer, test settings, ranking rule), the leaderboard, Fig. 2
    panels per model, Fig. 5a ablation panels (models with at least two ablation strategies),
    ablation tests, Fig. S9 transition heatmaps.

    Args:
        lb: the leaderboard.
        sort: optional column to order the table by (default: rank).
        figures: draw the matplotlib figures (False gives a table-only report).
        viewer_url: the address of a ``harness view`` of the same run (e.g.
            ``http://127.0.0.1:8766/``): each agent then links to its keyframes there. Without
            it the report is self-contained (no external link).

    Returns:
        The HTML document as a string.
    """
    lines = header_lines(lb)
    rows = lb.sorted_by(sort) if sort else lb.rows
    name = str(lb.run_info.get("data_name", "")) or "unknown data"
    title = f"Open-loop leaderboard — {name}"
    parts: list[str] = [
        "<!DOCTYPE html><html lang=en><head><meta charset=utf-8>",
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f'<p class="meta">{html.escape(lb.dataset_line)}</p>',
    ]
    if lb.disclaimer:
        parts.append(f'<div class="disclaimer">{html.escape(lb.disclaimer)}</div>')
    for ln in lines[2 if lb.disclaimer else 1:]:
        parts.append(f'<p class="meta">{html.escape(ln)}</p>')
    if viewer_url is not None:
        link = _viewer_link(viewer_url, "Open every keyframe in the viewer (harness view)")
        parts.append(f'<p class="meta">{link}</p>')
    parts += ["<h2>Leaderboard</h2>", _table(lb, rows, viewer_url)]

    cap = _caption(lb)
    parts += _fig2_section(lb, figures, cap)
    parts += _ablation_section(lb, figures, cap)
    parts += _transitions_section(lb, figures, cap)
    parts.append(f'<p class="meta">{html.escape(cap)}</p></body></html>')
    return "\n".join(parts)
