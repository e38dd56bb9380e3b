"""The schema reference comes from the declarations (issue 27, item 6): every table a part declares, every key with
its type, default and one-line doc; docs/schema.md is what ``python -m toolbox schema`` prints."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import toolbox
from toolbox.core.sections import schema, schema_markdown, sections

ROOT = Path(__file__).resolve().parent.parent


def test_docs_schema_page_is_the_generated_one():
    """docs/schema.md equals `python -m toolbox schema --format md` (regenerate it with that command)."""
    assert (ROOT / "docs" / "schema.md").read_text() == schema_markdown()


def test_every_table_and_key_is_documented():
    doc = schema()
    names = [t["name"] for t in doc["tables"]]
    assert names[:5] == ["plant", "model", "disturbance", "reference", "controller"]
    for t in doc["tables"]:
        assert t["doc"], t["name"]
        rows = t.get("keys", []) + [r for k in t.get("kinds", {}).values() for r in k["keys"]]
        assert rows, f"[{t['name']}] declares no keys"
        for r in rows:
            assert r["doc"] and r["type"] and r["default"], (t["name"], r)


@pytest.mark.parametrize("sec", [s.name for s in sections()])
def test_a_tables_documented_keys_are_the_keys_it_reads(sec):
    """Each key the schema names for a table of fixed keys is one its reader accepts, and an undocumented key is
    refused: the reference and the parser cannot drift apart."""
    s = toolbox.core.sections.section(sec)
    if s.keys is None:
        pytest.skip("a table chosen by kind: its kinds' keys are checked by the kinds' tests")
    base = toolbox.paper.scenario_dict("fig5b")
    documented = [r.name.split(".")[0] for r in s.keys()]
    with pytest.raises(toolbox.errors.ScenarioKeyError, match=r"unknown key 'not_a_key'"):
        toolbox.Scenario.from_dict({**base, sec: {**(base.get(sec) or {}), "not_a_key": 1}})
    for k in documented:
        if k in ("continuous", "discretize") or sec in ("estimator",):
            continue   # alternatives of num/den, and sub-tables: read with their own keys
        table = {**(base.get(sec) or {})}
        table.pop(k, None)
        try:
            toolbox.Scenario.from_dict({**base, sec: {**table, k: object()}})
        except toolbox.errors.ScenarioKeyError as exc:
            assert "unknown key" not in str(exc), (sec, k, exc)
        except toolbox.errors.ToolboxError:
            pass   # refused for its value, not for its name


def test_the_cli_prints_the_schema_as_markdown_and_json():
    md = subprocess.run([sys.executable, "-m", "toolbox", "schema"], cwd=ROOT, capture_output=True, text=True,
                        check=True).stdout
    assert md == schema_markdown()
    js = json.loads(subprocess.run([sys.executable, "-m", "toolbox", "schema", "--format", "json"], cwd=ROOT,
                                   capture_output=True, text=True, check=True).stdout)
    assert [t["name"] for t in js["tables"]] == [s.name for s in sections()]
