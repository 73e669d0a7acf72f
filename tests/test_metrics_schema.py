"""docs/metrics.schema.json describes what rcopt writes for a learning law other than PD: the
status of each law condition (``stability.law.conditions[].status``) can be every one of
:data:`rcopt.learning.analysis.STATUSES`, including the plant symbol's "proven (long-horizon
symbol)" that a gradient or norm-optimal design writes."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema

from rcopt.law_comparison import LawConditions
from rcopt.learning.analysis import STATUSES
from rcopt.learning.plant_symbol import plant_symbol_condition
from rcopt.problem import load_problem, problems_dir

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = json.loads((ROOT / "docs" / "metrics.schema.json").read_text())
LAW = SCHEMA["$defs"]["certificate"]["properties"]["law"]


def test_schema_lists_every_status_a_law_condition_can_have():
    status = LAW["properties"]["conditions"]["items"]["properties"]["status"]["enum"]
    assert sorted(status) == sorted(STATUSES)


def test_a_gradient_designs_law_part_validates(tmp_path):
    text = (problems_dir() / "painting.toml").read_text()
    assert "\n[ilc]\n" in text
    path = tmp_path / "grad.toml"
    path.write_text(text.replace("\n[ilc]\n", '\n[ilc]\nlaw = "gradient"\n', 1))
    spec = load_problem(path)
    # The plant's condition as a gradient design writes it (rcopt.law_comparison.plant_condition
    # with the symbol method), with an explicit step so that no power method runs.
    cond = plant_symbol_condition(spec, "gradient", step_size=1.0)
    assert cond.status == "proven (long-horizon symbol)"
    lc = LawConditions(law="gradient", holds=cond.holds, checked=(cond.summary(),),
                       not_checked=(), jacobian_norm=None, conditions=(cond,))
    # the keys rcopt.certificate.with_learning_law adds to LawConditions.as_dict()
    law = {**lc.as_dict(), "certified": False, "pd_analysis": "the ilc and plant.ilc parts"}
    law = json.loads(json.dumps(law))
    jsonschema.validate(law, {"$defs": SCHEMA["$defs"], **LAW})
