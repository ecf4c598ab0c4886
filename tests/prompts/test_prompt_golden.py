"""Golden tests: rendered prompts carry the paper's exact wording of Figs. S2-S8 (Supp. Note 3)."""

from __future__ import annotations

import dataclasses

import pytest
from prompt_paper_figures import (
    FIG_S2,
    FIG_S3,
    FIG_S4,
    FIG_S5_AUGMENTED,
    FIG_S5_STANDARD,
    FIG_S6_BASE,
    FIG_S6_SCOT,
    FIG_S7,
    FIG_S8,
)

from harness.prompts import load_registry, render, repo_templates_dir
from harness.types import PromptContext, SnapshotFrame

RA_SENTENCE = "You have a risk-averse personality, where the fear of negative loss (a collision) outweighs the desire for positive gain (successfully crossing)."
ADV_YES = "you have a certain opening advantage and are advised to accelerate."
ADV_NO = "you have no clear opening advantage and are advised to maintain your initial speed."
NAMES = {"ped": "pedestrian", "veh": "vehicle"}


@pytest.fixture(scope="module")
def registry():
    return load_registry([])  # repo templates only, whatever $HARNESS_TEMPLATES says


# Hand-chosen numbers and their expected text, worked out by hand (not by the code under test):
# 2 decimals, SVO fields 1 decimal, a value that rounds to zero loses its minus sign
# (docs/prompts.md "Numbers"). No value is an exact rounding tie.
INITIAL = {"ped_x0": (-12.3456, "-12.35"), "veh_y0": (-25.5, "-25.50"),
           "ped_v0": (1.2, "1.20"), "veh_v0": (4.0, "4.00")}
INITIAL_TEXT = {"{ped_initial_x}": "-12.35", "{veh_initial_y}": "-25.50",
                "{ped_initial_speed}": "1.20", "{veh_initial_speed}": "4.00"}
# field: (placeholder in the paper's Fig. S5, value, text) for three frames
FRAME_VALUES = [
    {"t": ("{t}", 0.0, "0.00"), "ped_x": ("{ped_x}", -12.3456, "-12.35"),
     "ped_v": ("{ped_speed}", 1.2, "1.20"), "ped_dist": ("{ped_dist}", 12.3456, "12.35"),
     "ped_ttc": ("{ped_ttcp}", 10.0, "10.00"), "veh_y": ("{veh_y}", -25.5, "-25.50"),
     "veh_v": ("{veh_speed}", 4.0, "4.00"), "veh_dist": ("{veh_dist}", 25.5, "25.50"),
     "veh_ttc": ("{veh_ttcp}", 6.3749, "6.37"), "svo_ped": ("{ped_SVO}", 45.04, "45.0"),
     "svo_veh": ("{veh_SVO}", -0.04, "0.0"), "cum_entropy": ("{cum_entropy}", 0.004, "0.00"),
     "svo_sum": ("{SVO_sum}", 45.0, "45.0")},
    {"t": ("{t}", 0.05, "0.05"), "ped_x": ("{ped_x}", -0.004, "0.00"),
     "ped_v": ("{ped_speed}", 0.0, "0.00"), "ped_dist": ("{ped_dist}", 0.004, "0.00"),
     "ped_ttc": ("{ped_ttcp}", 10.0, "10.00"), "veh_y": ("{veh_y}", -0.001, "0.00"),
     "veh_v": ("{veh_speed}", 6.0, "6.00"), "veh_dist": ("{veh_dist}", 0.001, "0.00"),
     "veh_ttc": ("{veh_ttcp}", 0.00016, "0.00"), "svo_ped": ("{ped_SVO}", -12.345, "-12.3"),
     "svo_veh": ("{veh_SVO}", 90.0, "90.0"), "cum_entropy": ("{cum_entropy}", 3.4567, "3.46"),
     "svo_sum": ("{SVO_sum}", 77.655, "77.7")},
    {"t": ("{t}", 0.1, "0.10"), "ped_x": ("{ped_x}", 2.499, "2.50"),
     "ped_v": ("{ped_speed}", 2.999, "3.00"), "ped_dist": ("{ped_dist}", 2.499, "2.50"),
     "ped_ttc": ("{ped_ttcp}", 0.8333, "0.83"), "veh_y": ("{veh_y}", -30.0, "-30.00"),
     "veh_v": ("{veh_speed}", 3.0, "3.00"), "veh_dist": ("{veh_dist}", 30.0, "30.00"),
     "veh_ttc": ("{veh_ttcp}", 9.996, "10.00"), "svo_ped": ("{ped_SVO}", 0.0, "0.0"),
     "svo_veh": ("{veh_SVO}", -45.96, "-46.0"), "cum_entropy": ("{cum_entropy}", 12.0, "12.00"),
     "svo_sum": ("{SVO_sum}", -45.96, "-46.0")},
]


def make_context(role="ped", *, n_frames=5, advantage=True, threshold=5.27) -> PromptContext:
    """``n_frames`` frames cycling through FRAME_VALUES, with the INITIAL conditions."""
    frames = tuple(
        SnapshotFrame(frame=i, **{k: v for k, (_ph, v, _text) in FRAME_VALUES[i % 3].items()})
        for i in range(n_frames)
    )
    return PromptContext(role=role, frames=frames, opening_advantage=advantage,
                         entropy_threshold=threshold, **{k: v for k, (v, _text) in INITIAL.items()})


def bold_heading(text: str) -> str:
    """The paper's '### X' headings render as '**X**' lines (docs/prompts.md)."""
    first, rest = text.split("\n", 1)
    assert first.startswith("### ")
    return f"**{first[4:]}**\n{rest}"


def exp_s2(ctx, ra=False) -> str:
    text, ra_part = FIG_S2.strip().split(" For RA: ")
    assert ra_part == RA_SENTENCE
    text = text.replace("{self role}", NAMES[ctx.role]).replace("{opponent role}", NAMES["veh" if ctx.role == "ped" else "ped"])
    return text + (" " + RA_SENTENCE if ra else "")


def exp_s3() -> str:
    text = bold_heading(FIG_S3.strip())
    for placeholder, value in INITIAL_TEXT.items():
        text = text.replace(placeholder, value)
    return text


def exp_s4() -> str:
    return bold_heading(FIG_S4.strip())


def frame_line(template: str, index: int) -> str:
    """The paper's frame line with the hand-computed texts of frame ``index`` (0-based)."""
    for placeholder, _value, text in FRAME_VALUES[index % 3].values():
        template = template.replace(placeholder, text)
    assert "{" not in template, template
    return template


def exp_s5(ctx, fig: str, drop: tuple[str, ...] = ()) -> str:
    paras = fig.strip().split("\n\n")
    # paras: title, intro, Frame 1 line, "…", Frame 20 line, closing sentence
    assert paras[3] == "…" and paras[2].startswith("Frame 1 | ") and paras[4].startswith("Frame 20 (Current frame) | ")
    assert paras[2].split(" | ", 1)[1] == paras[4].split(" | ", 1)[1]
    body = paras[2].split(" | ", 1)[1]
    for piece in drop:
        assert piece in body
        body = body.replace(piece, "")
    lines = []
    n = len(ctx.frames)
    for i in range(1, n + 1):
        label = f"Frame {i}" + (" (Current frame)" if i == n else "")
        lines.append(frame_line(f"{label} | {body}", i - 1))
    return "\n\n".join([paras[0], paras[1], "\n".join(lines), paras[5]])


def s7_parts(ctx, threshold_text: str):
    text = FIG_S7.strip()
    task, strategy = text.split("\n\n**Decision strategy", 1)
    strategy = "**Decision strategy" + strategy
    title, intro, items = strategy.split("\n\n", 2)
    raw = items.split("\n")
    starts = [i for i, ln in enumerate(raw) if ln[:3] in ("1. ", "2. ", "3. ")]
    chunks = ["\n".join(raw[a:b]) for a, b in zip(starts, starts[1:] + [len(raw)], strict=True)]
    blocks = {}
    for letter, chunk in zip("PVA", chunks, strict=True):
        blocks[letter] = chunk[3:]  # without the number
    blocks["P"] = blocks["P"].replace("5.27", threshold_text)
    yes_no = f"{ADV_YES} / {ADV_NO}"
    assert yes_no in blocks["A"]
    blocks["A"] = blocks["A"].replace(yes_no, ADV_YES if ctx.opening_advantage else ADV_NO)
    return task, title + "\n\n" + intro, blocks


def exp_decision(ctx, principles: str, threshold_text="5.27") -> str:
    task, head, blocks = s7_parts(ctx, threshold_text)
    if not principles:
        return task
    items = "\n".join(f"{i}. {blocks[p]}" for i, p in enumerate(principles, start=1))
    return f"{task}\n\n{head}\n\n{items}"


def assert_messages(prompt, system: str, user: str) -> None:
    assert [m["role"] for m in prompt.messages] == ["system", "user"]
    assert prompt.messages[0]["content"] == system
    assert prompt.messages[1]["content"] == user


def test_paper_figures_are_consistent():
    # Fig. S7's task part is Fig. S6 (top) word for word, as the paper says.
    assert FIG_S7.strip().split("\n\n**Decision strategy")[0] == FIG_S6_BASE.strip()
    assert FIG_S5_STANDARD.split("\n")[0] == FIG_S5_AUGMENTED.split("\n")[0] == "**Game history snapshot**"


@pytest.mark.parametrize("role", ["ped", "veh"])
@pytest.mark.parametrize("strategy", ["base", "ra", "scot"])
def test_standard_strategies_golden(registry, strategy, role):
    ctx = make_context(role)
    prompt = render(strategy, ctx, registry=registry)
    system = "\n\n".join([exp_s2(ctx, ra=strategy == "ra"), exp_s3(), exp_s4()])
    task = FIG_S6_SCOT.strip() if strategy == "scot" else FIG_S6_BASE.strip()
    user = "\n\n".join([exp_s5(ctx, FIG_S5_STANDARD), task, FIG_S8.strip()])
    assert_messages(prompt, system, user)
    assert prompt.template_id == strategy and prompt.template_version == "1.0"
    assert len(prompt.template_hash) == 64


@pytest.mark.parametrize("role", ["ped", "veh"])
@pytest.mark.parametrize("advantage", [True, False])
def test_hsn_golden(registry, role, advantage):
    ctx = make_context(role, advantage=advantage, n_frames=20)
    prompt = render("hsn", ctx, registry=registry)
    system = "\n\n".join([exp_s2(ctx), exp_s3(), exp_s4()])
    user = "\n\n".join([exp_s5(ctx, FIG_S5_AUGMENTED), exp_decision(ctx, "PVA"), FIG_S8.strip()])
    assert_messages(prompt, system, user)
    text = prompt.messages[1]["content"]
    assert (ADV_YES in text) is advantage and (ADV_NO in text) is (not advantage)
    assert "Frame 20 (Current frame) | " in text and "Frame 21" not in text
    assert text.count("(Current frame)") == 1


def test_threshold_renders_from_context(registry):
    ctx = make_context(threshold=4.1234)
    text = render("hsn", ctx, registry=registry).messages[1]["content"]
    assert "typically less than 4.12." in text and "exceeds 4.12, it" in text
    assert "5.27" not in text


SVO_PIECES = (", SVO: {ped_SVO}", ", SVO: {veh_SVO}")
ENTROPY_PIECE = "Cumulative entropy: {cum_entropy}, "
SUM_PIECE = ", Sum of SVO: {SVO_sum}"


@pytest.mark.parametrize(
    ("strategy", "principles", "drop"),
    [
        ("p", "P", (*SVO_PIECES, SUM_PIECE)),
        ("v", "V", (ENTROPY_PIECE,)),
        ("a", "A", None),
        ("pv", "PV", ()),
        ("pa", "PA", (*SVO_PIECES, SUM_PIECE)),
        ("va", "VA", (ENTROPY_PIECE,)),
    ],
)
def test_ablations_golden(registry, strategy, principles, drop):
    ctx = make_context("veh", advantage=False)
    prompt = render(strategy, ctx, registry=registry)
    if drop is None:
        snapshot = exp_s5(ctx, FIG_S5_STANDARD)
    else:
        snapshot = exp_s5(ctx, FIG_S5_AUGMENTED, drop)
    system = "\n\n".join([exp_s2(ctx), exp_s3(), exp_s4()])
    user = "\n\n".join([snapshot, exp_decision(ctx, principles), FIG_S8.strip()])
    assert_messages(prompt, system, user)


def test_v_snapshot_suffix_is_sum_only(registry):
    line = render("v", make_context(), registry=registry).messages[1]["content"].split("\n")[4]
    assert line.startswith("Frame 1 | ") and "SVO: 45.0]" in line and "SVO: 0.0]" in line
    assert line.endswith("] | Sum of SVO: 45.0")


def test_every_strategy_same_message_layout(registry):
    ctx = make_context()
    for tid in registry.ids():
        prompt = render(tid, ctx, registry=registry)
        assert [m["role"] for m in prompt.messages] == ["system", "user"]
        assert prompt.messages[0]["content"].startswith("**Role definition**")
        assert prompt.messages[1]["content"].startswith("**Game history snapshot**")
        assert prompt.messages[1]["content"].endswith(FIG_S8.strip().split("\n")[-1])


def test_repo_has_the_ten_strategies(registry):
    assert registry.ids() == ["base", "scot", "ra", "hsn", "a", "v", "p", "va", "pa", "pv"]
    assert repo_templates_dir().joinpath("partials", "layout.md.j2").is_file()
    fields = {t.id: sorted(t.snapshot_fields) for t in registry.list()}
    assert fields == {
        "base": [], "scot": [], "ra": [], "a": [],
        "hsn": ["cum_entropy", "svo", "svo_sum"], "pv": ["cum_entropy", "svo", "svo_sum"],
        "p": ["cum_entropy"], "pa": ["cum_entropy"], "v": ["svo", "svo_sum"], "va": ["svo", "svo_sum"],
    }


def test_negative_zero_and_rounding(registry):
    ctx = make_context(n_frames=1)
    f = dataclasses.replace(ctx.frames[0], ped_x=-0.001, ped_dist=0.001, veh_y=1.005)
    text = render("base", dataclasses.replace(ctx, frames=(f,)), registry=registry).messages[1]["content"]
    assert "Frame 1 (Current frame) | Time: 0.00 | Pedestrian: [Position: 0.00, Speed: 1.20, Distance to intersection: 0.00" in text
    # 1.005 is stored as 1.00499999999999989...: it rounds down
    assert "Vehicle: [Position: 1.00, Speed: 4.00" in text
