"""harness.report: leaderboards and reports of the open-loop evaluation (terminal, Markdown,
CSV, JSON, self-contained HTML with the Fig. 2 / Fig. 5a / Fig. S9 figures)."""

from harness.report.leaderboard import (
    COLUMNS,
    RANKING_RULE,
    SYNTHETIC_DISCLAIMER,
    Leaderboard,
    LeaderboardRow,
    RunInfo,
    build_leaderboard,
    dataset_line,
    disclaimer,
    rank_rows,
)

__all__ = [
    "COLUMNS", "RANKING_RULE", "SYNTHETIC_DISCLAIMER", "FORMATS",
    "Leaderboard", "LeaderboardRow", "RunInfo", "build_leaderboard", "dataset_line",
    "disclaimer", "rank_rows", "render",
]

#: Output formats of :func:`render`.
FORMATS: tuple[str, ...] = ("table", "md", "csv", "json", "html")


def render(lb: Leaderboard, fmt: str = "table", sort: str | None = None) -> str:
    """Render a leaderboard as ``table`` (plain-text rich table), ``md``, ``csv``, ``json`` or
    ``html``.

    Raises:
        ValueError: unknown format.
    """
    from harness.report import formats as _r

    if fmt == "table":
        return _r.to_text(lb, sort)
    if fmt == "md":
        return _r.to_markdown(lb, sort)
    if fmt == "csv":
        return _r.to_csv(lb, sort)
    if fmt == "json":
        return _r.to_json(lb, sort)
    if fmt == "html":
        from harness.report.html import to_html

        return to_html(lb, sort)
    raise ValueError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
