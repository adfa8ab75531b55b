"""docs/parameters.md is generated from the settings dataclasses (scripts/params_doc.py): the committed
page must equal what the dataclasses say now, so a changed default or description cannot leave it stale."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _params_doc():
    spec = importlib.util.spec_from_file_location("params_doc", ROOT / "scripts" / "params_doc.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_committed_parameters_page_equals_the_generated_one():
    generated = _params_doc().generate()
    committed = (ROOT / "docs" / "parameters.md").read_text()
    assert committed == generated, "docs/parameters.md is out of date: run python scripts/params_doc.py --write"


def test_the_page_lists_every_parameter_with_its_default():
    import dataclasses

    from tfnmpc_ros.core.params import SECTIONS

    text = (ROOT / "docs" / "parameters.md").read_text()
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            assert f"| `{section}.{f.name}` |" in text, f"{section}.{f.name} missing from docs/parameters.md"
    assert "| `guidance.min_clearance_m` | `10.0` |" in text
