"""The simulated human-AI evaluation (Fig. 4a, Supp. Note 2.2)."""

from __future__ import annotations

import asyncio
from collections import Counter

from harness.closedloop.humanai import humanai_participants, run_humanai
from harness.policies import resolve
from harness.population import population_traits


def test_participants_follow_table_s7_and_are_new():
    ids, cohorts, traits = humanai_participants(0)
    assert ids[0] == "C01-1" and ids[-1] == "C08-3" and len(ids) == 24
    assert Counter(cohorts) == {"M<30": 6, "F<30": 6, "M>=30": 6, "F>=30": 6}
    _, pop = population_traits(0)
    assert traits.assertiveness[0] not in set(pop.assertiveness.tolist())


def test_full_factorial_per_participant_in_six_blocks():
    pols = [resolve("hold"), resolve("robot-neutral")]
    res = asyncio.run(run_humanai(pols, seed=1))
    assert len(res.trial) == 24 * 2 * 2 * 3 * 3  # 72 trials each with 2 policies x 36
    one = res.participant == "C05-2"
    cells = Counter(zip(res.policy[one], res.agent_role[one], res.position_condition[one],
                        res.speed_condition[one], strict=True))
    assert len(cells) == 36 and set(cells.values()) == {1}
    assert Counter(res.block[one]) == {b: 6 for b in range(1, 7)}
    ped, veh, ps, vs, _ = res.columns()
    agent_ped = res.agent_role == "ped"
    assert (ped[agent_ped] == res.policy[agent_ped]).all()
    assert (ps[agent_ped] == res.agent_score[agent_ped]).all()


def test_humanai_report_names_the_students_as_synthetic(tmp_path):
    """The disclaimer names the participants *and* each policy trained on synthetic data."""
    import json

    from typer.testing import CliRunner

    from harness.cli import app
    from harness.data.io import write_dataset
    from harness.population import generate_population

    data = tmp_path / "data"
    write_dataset(generate_population(0, n_groups=1).human_human, data)
    r = CliRunner().invoke(app, ["humanai", "hold", "student:h1-2", "--data", str(data),
                                 "--out", str(tmp_path / "h")])
    assert r.exit_code == 0, r.output
    note = json.loads((tmp_path / "h" / "report.json").read_text())["disclaimer"]
    assert "SYNTHETIC PARTICIPANTS" in note and "SYNTHETIC: student:h1-2 is" in note
