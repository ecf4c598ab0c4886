"""Template discovery, hashing, StrictUndefined, validation and strategy selectors (Supp. Note 3)."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest

from harness.prompts import (
    TemplateError,
    TemplateRegistry,
    load_registry,
    render,
    resolve_strategies,
    sample_context,
    validate,
)
from harness.prompts.templates import repo_templates_dir, template_dirs

HEADER = '---\nid: {id}\nversion: "0.1"\ndescription: "test"\nsnapshot: {snap}\n---\n'


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def tmp_templates(tmp_path) -> Path:
    dst = tmp_path / "templates"
    shutil.copytree(repo_templates_dir(), dst)
    return dst


@pytest.fixture
def ctx():
    return sample_context("ped", n_frames=4)


def test_hash_changes_when_a_partial_changes(tmp_templates, ctx):
    reg = TemplateRegistry([tmp_templates])
    before = {t: reg.template_hash(t) for t in reg.ids()}
    assert len(set(before.values())) == len(before)  # all different
    assert render("hsn", ctx, registry=reg).template_hash == before["hsn"]
    part = tmp_templates / "partials" / "norm_value_alignment.md.j2"
    part.write_text(part.read_text() + "   - An extra line.\n")
    after = {t: reg.template_hash(t) for t in reg.ids()}
    # every template includes the layout which includes the norms partials: all change
    assert all(after[t] != before[t] for t in before)
    prompt = render("hsn", ctx, registry=reg)
    assert prompt.template_hash == after["hsn"] and "   - An extra line." in prompt.messages[1]["content"]
    # unchanged content -> same hash (deterministic)
    assert TemplateRegistry([tmp_templates]).template_hash("hsn") == after["hsn"]


def test_hash_covers_the_strategy_file_itself(tmp_templates):
    reg = TemplateRegistry([tmp_templates])
    h = reg.template_hash("ra")
    f = tmp_templates / "ra.md.j2"
    f.write_text(f.read_text().replace('version: "1.0"', 'version: "1.1"'))
    assert reg.template_hash("ra") != h
    assert reg.info("ra").version == "1.1"


def test_user_dir_overrides_a_partial_and_adds_a_strategy(tmp_path, ctx):
    user = tmp_path / "user"
    write(user / "partials" / "output_specification.md.j2", "**Output specification**\n\nJust a number.\n")
    write(user / "terse.md.j2", HEADER.format(id="terse", snap="standard") + '{% extends "partials/layout.md.j2" %}\n')
    reg = load_registry(user)
    assert "terse" in reg.ids() and reg.ids()[-1] == "terse"
    out = render("base", ctx, registry=reg).messages[1]["content"]
    assert out.endswith("**Output specification**\n\nJust a number.")
    assert reg.template_hash("base") != load_registry([]).template_hash("base")
    assert resolve_strategies("paper,terse", reg) == ["base", "scot", "ra", "hsn", "terse"]
    assert resolve_strategies("all", reg)[-1] == "terse"


def test_env_var_adds_templates(tmp_path, monkeypatch, ctx):
    user = tmp_path / "envdir"
    write(user / "solo.md.j2", HEADER.format(id="solo", snap="[svo]") + "Hi {{ self_role }}, {{ n_frames }} frames.\n")
    monkeypatch.setenv("HARNESS_TEMPLATES", str(user))
    assert template_dirs()[0] == user
    assert "solo" in resolve_strategies("all", load_registry())
    prompt = render("solo", ctx)
    assert prompt.messages == ({"role": "user", "content": "Hi pedestrian, 4 frames."},)
    monkeypatch.setenv("HARNESS_TEMPLATES", str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="missing"):
        load_registry()


def test_resolve_strategies_groups_and_errors():
    reg = load_registry([])
    assert resolve_strategies("paper", reg) == ["base", "scot", "ra", "hsn"]
    assert resolve_strategies("ablations", reg) == ["base", "a", "v", "p", "va", "pa", "pv", "hsn"]
    assert resolve_strategies(" hsn , base,hsn ", reg) == ["hsn", "base"]
    assert resolve_strategies("paper,ablations", reg) == ["base", "scot", "ra", "hsn", "a", "v", "p", "va", "pa", "pv"]
    assert resolve_strategies("ALL", reg) == reg.ids()
    with pytest.raises(ValueError, match="unknown strategy 'nope'.*available: base"):
        resolve_strategies("base,nope", reg)
    with pytest.raises(ValueError, match="empty"):
        resolve_strategies(" , ", reg)


def test_strict_undefined_raises_with_file_and_line(tmp_path, ctx):
    user = tmp_path / "u"
    f = write(user / "bad.md.j2", HEADER.format(id="bad", snap="standard") + "line one\n{{ self_role }}\n{{ no_such_var }}\n")
    with pytest.raises(TemplateError) as info:
        render("bad", ctx, registry=load_registry(user))
    assert info.value.file == str(f.resolve()) and info.value.line == 9
    assert "no_such_var" in info.value.message


def test_undefined_attribute_in_partial_reports_partial(tmp_path, ctx):
    user = tmp_path / "u"
    p = write(user / "partials" / "x.md.j2", "ok\n{{ frames[0].no_attr }}\n")
    write(user / "usex.md.j2", HEADER.format(id="usex", snap="standard") + '{% include "partials/x.md.j2" %}\n')
    with pytest.raises(TemplateError) as info:
        render("usex", ctx, registry=load_registry(user))
    assert (info.value.file, info.value.line) == (str(p.resolve()), 2)


def test_render_needs_augmented_fields(ctx):
    plain = sample_context("veh", augmented=False)
    assert render("base", plain).messages[1]["content"].count("SVO") == 0
    with pytest.raises(ValueError, match=r"'hsn'.*svo_ped.*frame 1"):
        render("hsn", plain)
    with pytest.raises(ValueError, match="no frames"):
        render("base", dataclasses.replace(ctx, frames=()))
    with pytest.raises(KeyError, match="unknown template 'zzz'"):
        render("zzz", ctx)


@pytest.mark.parametrize(
    ("body", "line", "needle"),
    [
        ("a\n{% if x %}\nb\n", 9, "syntax"),  # unclosed if: Jinja reports the last line
        ("a\nb\n{{ 1 + }}\n", 9, "syntax"),
        ("a\n\n{{ undefined_thing }}\n", 9, "undefined_thing"),
        ('x\n{% include "partials/nope.md.j2" %}\n', 8, "missing partial 'partials/nope.md.j2'"),
        ("{{ frames | num }}\n", 7, "TypeError"),
    ],
)
def test_validate_reports_file_and_line(tmp_path, body, line, needle):
    f = write(tmp_path / "t" / "broken.md.j2", HEADER.format(id="broken", snap="standard") + body)
    issues = validate(f)
    assert len(issues) == 1, issues
    assert issues[0].file == str(f.resolve())
    assert issues[0].line == line, issues
    assert needle.lower() in issues[0].message.lower()
    assert str(issues[0]).startswith(f"{f.resolve()}:{line}: ")


@pytest.mark.parametrize(
    ("header", "line", "needle"),
    [
        ("no front matter\n", 1, "missing YAML front matter"),
        ('---\nid: broken\nversion: "1"\nsnapshot: standard\n---\n', 1, "missing header field 'description'"),
        ('---\nid: other\nversion: "1"\ndescription: d\nsnapshot: standard\n---\n', 2, "must equal the file name"),
        ('---\nid: broken\nversion: "1"\ndescription: d\nsnapshot: [svo, speed]\n---\n', 5, "unknown snapshot field"),
        ('---\nid: broken\nversion: "1"\ndescription: d\nsnapshot: fancy\n---\n', 5, "snapshot must be"),
        ('---\nid: broken\nversion: "1"\ndescription: d\nsnapshot: standard\ncolour: red\n---\n', 6, "unknown header field 'colour'"),
        ('---\nid: broken\nversion: "1"\ndescription: a: b: c\nsnapshot: standard\n---\n', 4, "invalid YAML"),
        ('---\nid: broken\nversion: "1"\n', 1, "never closed"),
    ],
)
def test_validate_header_errors(tmp_path, header, line, needle):
    f = write(tmp_path / "t" / "broken.md.j2", header + "text\n")
    issues = validate(f)
    assert [(i.line, needle in i.message) for i in issues] == [(line, True)], issues


def test_validate_repo_and_broken_partial_in_dir(tmp_templates):
    assert validate(repo_templates_dir()) == []
    assert validate(tmp_templates) == []
    part = tmp_templates / "partials" / "snapshot.md.j2"
    lines = part.read_text().split("\n")
    lines[10] = lines[10] + "{{ f.nonexistent_field }}"
    part.write_text("\n".join(lines))
    issues = validate(tmp_templates)
    assert issues and all(i.file == str(part.resolve()) and i.line == 11 for i in issues), issues
    # validating a single partial file checks its syntax
    (tmp_templates / "partials" / "junk.md.j2").write_text("{% for %}\n")
    assert validate(tmp_templates / "partials" / "junk.md.j2")[0].line == 1


def test_dynamic_include_rejected(tmp_path, ctx):
    user = tmp_path / "u"
    f = write(user / "dyn.md.j2", HEADER.format(id="dyn", snap="standard") + '{% include "partials/" ~ role ~ ".md.j2" %}\n')
    issues = validate(f)
    assert issues[0].line == 7 and "dynamic" in issues[0].message


def test_unknown_principle_fails(tmp_path, ctx):
    user = tmp_path / "u"
    write(user / "q.md.j2", HEADER.format(id="q", snap="standard") + '{% extends "partials/layout.md.j2" %}\n{% set principles = ["Q"] %}\n')
    with pytest.raises(TemplateError, match="unknown principle Q"):
        render("q", ctx, registry=load_registry(user))


def test_new_template_with_sandbox(tmp_path, ctx):
    user = tmp_path / "u"
    write(user / "evil.md.j2", HEADER.format(id="evil", snap="standard") + "{{ frames.__class__.__mro__ }}\n")
    with pytest.raises(TemplateError):
        render("evil", ctx, registry=load_registry(user))
