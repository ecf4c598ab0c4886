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


# --- hostile templates (user template directories are untrusted; docs/prompts.md "Limits") -----

def hostile(tmp_path, body: str, tid: str = "evil", files: dict[str, str] | None = None) -> Path:
    """A user directory with one strategy ``tid`` (header + ``body``) and extra ``files``."""
    user = tmp_path / "u"
    write(user / f"{tid}.md.j2", HEADER.format(id=tid, snap="standard") + body)
    for name, text in (files or {}).items():
        write(user / name, text)
    return user


def assert_refused(user: Path, ctx, *, line: int, needle: str, tid: str = "evil", registry=None):
    """render, template_hash / info or validate: a TemplateError at file:line, one line."""
    reg = registry or TemplateRegistry([user, repo_templates_dir()])
    with pytest.raises(TemplateError) as info:
        reg.render(tid, ctx)
    err = info.value
    assert err.line == line, err
    assert needle.lower() in err.message.lower(), err
    assert "\n" not in str(err)
    return err


@pytest.mark.parametrize(
    ("target", "needle"),
    [
        ("../../../../etc/passwd", "unsafe partial name"),
        ("partials/../../../../etc/passwd", "unsafe partial name"),
        ("/etc/passwd", "unsafe partial name"),
        ("partials/x.txt", "must end in .md.j2"),
    ],
)
def test_include_outside_the_templates_directory_is_refused(tmp_path, ctx, target, needle):
    user = hostile(tmp_path, f'ok\n{{% include "{target}" %}}\n')
    f = (user / "evil.md.j2").resolve()
    reg = TemplateRegistry([user, repo_templates_dir()])
    for call in (lambda: reg.template_hash("evil"), lambda: reg.render("evil", ctx),
                 lambda: reg.dependencies("evil")):
        with pytest.raises(TemplateError) as info:
            call()
        assert (info.value.file, info.value.line) == (str(f), 8), info.value
        assert needle in info.value.message
    issues = validate(f)
    assert [(i.file, i.line) for i in issues] == [(str(f), 8)] and needle in issues[0].message
    # the other strategies of the same registry still work
    assert reg.render("base", ctx).messages[0]["role"] == "system"
    assert {"base", "hsn"} <= set(reg.ids()) and reg.info("hsn").id == "hsn"


def test_symlinked_partial_outside_the_directory_is_never_rendered(tmp_path, ctx):
    secret = write(tmp_path / "outside" / "secret.md.j2", "TOP SECRET root:x:0:0\n")
    user = hostile(tmp_path, 'a\n{% include "partials/s.md.j2" %}\n')
    (user / "partials").mkdir()
    (user / "partials" / "s.md.j2").symlink_to(secret)
    reg = TemplateRegistry([user, repo_templates_dir()])
    with pytest.raises(TemplateError) as info:
        reg.render("evil", ctx)
    assert "outside the templates directory" in info.value.message and info.value.line == 8
    assert "TOP SECRET" not in str(info.value)
    with pytest.raises(TemplateError, match="outside the templates directory"):
        reg.template_hash("evil")
    # /etc/passwd itself, as a partial and as a strategy file
    if Path("/etc/passwd").is_file():
        (user / "partials" / "s.md.j2").unlink()
        (user / "partials" / "s.md.j2").symlink_to("/etc/passwd")
        with pytest.raises(TemplateError, match="outside the templates directory"):
            reg.render("evil", ctx)
        (user / "leak.md.j2").symlink_to("/etc/passwd")
        with pytest.raises(TemplateError, match="outside the templates directory"):
            reg.info("leak")
        issues = validate(user)
        assert {Path(i.file).name for i in issues} >= {"leak.md.j2", "evil.md.j2"}, issues
        assert not any("root:" in i.message for i in issues)
    # a symlink that stays inside the directory is fine
    (user / "partials" / "s.md.j2").unlink()
    write(user / "partials" / "real.md.j2", "inside\n")
    (user / "partials" / "s.md.j2").symlink_to(user / "partials" / "real.md.j2")
    assert reg.render("evil", ctx).messages[0]["content"] == "a\ninside"


@pytest.mark.parametrize(
    ("body", "line", "needle"),
    [
        ("x\n{% for i in range(10**9) %}{% endfor %}\n", 8, "range"),
        ("x\n{% for i in range(100000) %}{% for j in range(100000) %}{% endfor %}{% endfor %}\n", 8, "range"),
        ("x\n{% for i in range(9000) %}{% for j in range(9000) %}{% endfor %}{% endfor %}\n", 8, "loop iterations"),
        ("x\n{{ 9**(9**9) }}\n", 8, "power"),
        ("x\n{{ 9.5**(9**9) }}\n", 8, "power"),
        ("x\n{% set n = 2**4000 %}{{ n * n * n }}\n", 8, "integer"),
        ("x\n{{ 'a'*300000000 }}\n", 8, "longer than"),
        ("x\n{{ ['a']*300000000 }}\n", 8, "longer than"),
        ("x\n{{ '%0300000000d' % 1 }}\n", 8, "format width"),
        ("x\n{{ '{:>300000000}'.format(1) }}\n", 8, "format width"),
        ("x\n{{ 'a'|center(300000000) }}\n", 8, "argument"),
        ("x\n{{ 'a'|indent(300000000) }}\n", 8, "argument"),
        ("x\n{{ 'a'.ljust(300000000) }}\n", 8, "ljust"),
        ("x\n{{ lipsum(100000) }}\n", 8, "lipsum"),
        ("x\n{% set ns = namespace(s='ab') %}{% for i in range(40) %}{% set ns.s = ns.s ~ ns.s %}{% endfor %}\n", 8, "longer than"),
        ("x\n{% set ns = namespace(s='ab') %}{% for i in range(40) %}{% set ns.s = ns.s + ns.s %}{% endfor %}\n", 8, "longer than"),
        ("x\n{% set ns = namespace(l=[1]) %}{% for i in range(40) %}{% set ns.l = [ns.l, ns.l] %}{% endfor %}\n", 8, "too large"),
        ("x\n{% set s = 'ab'|replace('', 'x'*200000) %}{{ s|replace('x', 'y'*200000) }}\n", 8, "longer than"),
        ("x\n{% set l = range(9000)|list %}{{ l|join('x'*200000) }}\n", 8, "longer than"),
        ("{% for i in range(9000) %}" + "y" * 100 + "{% endfor %}\n", 7, "prompt exceeds"),
        ("{% macro m(n) %}{{ m(n + 1) }}{% endmacro %}\n{{ m(0) }}\n", 7, "nested calls"),
        ("x\n{{ 1/0 }}\n", 8, "ZeroDivisionError"),
    ],
)
def test_render_is_bounded(tmp_path, ctx, body, line, needle):
    user = hostile(tmp_path, body)
    assert_refused(user, ctx, line=line, needle=needle)
    issues = validate(user)
    assert len(issues) == 1 and issues[0].line == line, issues


def test_render_time_is_bounded(tmp_path, ctx):
    from harness.prompts import RenderLimits

    # 2**40 macro calls, no loop, no output, shallow recursion: only the clock stops it
    body = ("{% macro m(n) %}{% if n %}{{ m(n - 1) }}{{ m(n - 1) }}{% endif %}{% endmacro %}\n"
            "x\n{{ m(40) }}\n")
    user = hostile(tmp_path, body)
    reg = TemplateRegistry([user, repo_templates_dir()], limits=RenderLimits(timeout_s=0.3))
    err = assert_refused(user, ctx, line=7, needle="time limit", registry=reg)
    assert "0.3 s" in err.message
    assert reg.render("base", ctx).template_id == "base"  # the limits do not hurt real prompts


def test_include_cycle_is_refused(tmp_path, ctx):
    user = hostile(tmp_path, 'a\n{% include "partials/x.md.j2" %}\n', files={
        "partials/x.md.j2": '{% include "partials/y.md.j2" %}\n',
        "partials/y.md.j2": 'b\n{% include "partials/x.md.j2" %}\n'})
    with pytest.raises(TemplateError, match="include cycle") as info:
        TemplateRegistry([user]).template_hash("evil")
    assert info.value.file.endswith("y.md.j2") and info.value.line == 2


def test_undecodable_or_huge_files_are_template_errors(tmp_path, ctx):
    user = tmp_path / "u"
    f = write(user / "bin.md.j2", HEADER.format(id="bin", snap="standard") + "ok\n")
    f.write_bytes(f.read_bytes() + b"caf\xe9 \xff\xfe\n")
    big = write(user / "big.md.j2", HEADER.format(id="big", snap="standard") + "y" * 300_000 + "\n")
    write(user / "good.md.j2", HEADER.format(id="good", snap="standard") + "fine {{ n_frames }}\n")
    reg = TemplateRegistry([user, repo_templates_dir()])
    for tid, file, line, needle in (("bin", f, 8, "not UTF-8"), ("big", big, 0, "bytes")):
        for call in (lambda t=tid: reg.info(t), lambda t=tid: reg.template_hash(t),
                     lambda t=tid: reg.render(t, ctx)):
            with pytest.raises(TemplateError) as info:
                call()
            assert info.value.file == str(file.resolve()) and needle in info.value.message
            assert info.value.line == line
    assert reg.render("good", ctx).messages[0]["content"] == "fine 4"
    issues = validate(user)
    assert sorted(Path(i.file).name for i in issues) == ["big.md.j2", "bin.md.j2"], issues


def test_one_exception_type_for_every_template_problem(tmp_path, ctx):
    with pytest.raises(TemplateError):
        load_registry([]).render("no-such-template", ctx)
    with pytest.raises(KeyError):  # still a KeyError for older callers
        load_registry([]).info("no-such-template")
    assert issubclass(TemplateError, ValueError)


def test_hostile_yaml_headers(tmp_path):
    levels = ["&a [x, x, x, x, x, x, x, x, x]"] + [
        f"&{c} [{', '.join(['*' + p] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi", strict=True)]
    bomb = "[" + ", ".join(levels) + "]"  # 9**9 leaves through aliases, inside one key
    for key, value, needle in (("snapshot", bomb, "snapshot must be"), ("version", bomb, "invalid version"),
                               ("description", "[" * 3000 + "]" * 3000, "nested too deeply")):
        header = {"id": "hy", "version": '"1"', "description": "d", "snapshot": "standard", key: value}
        f = write(tmp_path / key / "hy.md.j2", "---\n" + "".join(f"{k}: {v}\n" for k, v in header.items()) + "---\nx\n")
        issues = validate(f)
        assert len(issues) == 1 and needle in issues[0].message, issues
        assert len(issues[0].message) < 300
