"""``harness templates`` CLI (list, show, render --context, validate)."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from harness.commands.templates import app
from harness.prompts import context_to_dict, sample_context

runner = CliRunner()


def test_list_json_and_user_dir(tmp_path):
    (tmp_path / "extra.md.j2").write_text('---\nid: extra\nversion: "2"\ndescription: "x"\nsnapshot: [cum_entropy]\n---\nHello\n')
    res = runner.invoke(app, ["--templates", str(tmp_path), "list", "--json"])
    assert res.exit_code == 0, res.output
    rows = {r["id"]: r for r in json.loads(res.output)}
    assert rows["extra"]["augmented_fields"] == ["cum_entropy"] and rows["extra"]["snapshot"] == "partial"
    assert rows["hsn"]["snapshot"] == "augmented" and rows["base"]["snapshot"] == "standard"


def test_render_from_context_file(tmp_path):
    data = context_to_dict(sample_context("ped", n_frames=3, opening_advantage=False))
    # minimal frames: dist and ttc are derived
    for f in data["frames"]:
        for k in ("ped_dist", "veh_dist", "ped_ttc", "veh_ttc", "frame"):
            f.pop(k)
    path = tmp_path / "ctx.json"
    path.write_text(json.dumps(data))
    res = runner.invoke(app, ["render", "hsn", "--context", str(path), "--role", "veh", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["template_id"] == "hsn" and len(out["template_hash"]) == 64
    assert "playing the role of vehicle" in out["messages"][0]["content"]
    assert "no clear opening advantage" in out["messages"][1]["content"]
    assert "Frame 3 (Current frame) | Time: 0.10 | Pedestrian: [Position: -14.85, Speed: 1.50, Distance to intersection: 14.85, Estimated time to intersection: 9.90, SVO: 46.0]" in out["messages"][1]["content"]


def test_render_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"role": "ped", "ped_x0": 1}')
    res = runner.invoke(app, ["render", "base", "--context", str(bad)])
    # invalid input is exit code 2 everywhere (harness/exitcodes.py)
    assert res.exit_code == 2 and "bad.json" in res.output and "missing field 'veh_y0'" in res.output
    res = runner.invoke(app, ["render", "nope"])
    assert res.exit_code == 2 and "unknown template 'nope'" in res.output


def test_show_and_sample_context():
    res = runner.invoke(app, ["show", "ra"])
    assert res.exit_code == 0 and "partials/risk_averse.md.j2" in res.output and "set risk_averse = true" in res.output
    res = runner.invoke(app, ["show", "ra", "--rendered", "--role", "veh"])
    assert res.exit_code == 0 and "You have a risk-averse personality" in res.output
    res = runner.invoke(app, ["sample-context", "--frames", "2"])
    assert res.exit_code == 0 and len(json.loads(res.output)["frames"]) == 2


def test_validate_command(tmp_path):
    assert runner.invoke(app, ["validate"]).exit_code == 0
    f = tmp_path / "broken.md.j2"
    f.write_text('---\nid: broken\nversion: "1"\ndescription: "x"\nsnapshot: standard\n---\nok\n{{ nope }}\n')
    res = runner.invoke(app, ["validate", str(f)])
    assert res.exit_code == 1 and f"{f.resolve()}:8: undefined variable" in res.output


def test_one_bad_file_does_not_break_list_or_validate(tmp_path):
    head = '---\nid: {id}\nversion: "1"\ndescription: "x"\nsnapshot: standard\n---\n'
    (tmp_path / "trav.md.j2").write_text(head.format(id="trav") + '{% include "../../../../etc/passwd" %}\n')
    (tmp_path / "loop.md.j2").write_text(head.format(id="loop") + "x\n{% for i in range(10**9) %}{% endfor %}\n")
    (tmp_path / "bin.md.j2").write_bytes(head.format(id="bin").encode() + b"\xff\xfe\n")
    (tmp_path / "good.md.j2").write_text(head.format(id="good") + "Hello {{ self_role }}\n")
    res = runner.invoke(app, ["--templates", str(tmp_path), "list", "--json"])
    assert res.exit_code == 0, res.output
    rows = {r["id"]: r for r in json.loads(res.output)}
    assert "unsafe partial name" in rows["trav"]["error"] and f"{tmp_path.resolve()}/trav.md.j2:7:" in rows["trav"]["error"]
    assert "not UTF-8" in rows["bin"]["error"]
    assert "error" not in rows["good"] and "error" not in rows["hsn"] and "error" not in rows["loop"]
    res = runner.invoke(app, ["--templates", str(tmp_path), "validate", str(tmp_path)])
    assert res.exit_code == 1
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert {ln.split(":")[0].rsplit("/", 1)[-1] for ln in lines if ".md.j2:" in ln} == {"trav.md.j2", "loop.md.j2", "bin.md.j2"}
    assert "Traceback" not in res.output
    res = runner.invoke(app, ["--templates", str(tmp_path), "render", "loop"])
    assert res.exit_code == 2 and "loop.md.j2:8:" in res.output and "range" in res.output
