"""The layers of docs/architecture.md hold: no upward import, no circle, no ROS or plotting in core,
and the graph in the doc is the one the imports give."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def graph():
    spec = importlib.util.spec_from_file_location("import_graph", ROOT / "scripts" / "import_graph.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def problems_of(graph, root):
    graph.ROOT = root
    modules, edges, problems = graph.collect()
    return modules, edges, problems + graph.check(modules, edges)


def test_the_package_has_no_upward_import_and_no_circle(graph):
    modules, _, problems = problems_of(graph, ROOT)
    assert len(modules) > 40
    assert problems == []


def test_the_documented_graph_is_the_generated_one(graph):
    modules, edges, _ = problems_of(graph, ROOT)
    assert graph.render(modules, edges) in (ROOT / "docs" / "architecture.md").read_text()


def _tree(tmp_path, files):
    for name, text in files.items():
        p = tmp_path / "tfnmpc_ros" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for d in list((tmp_path / "tfnmpc_ros").rglob("*")):
        if d.is_dir() and not (d / "__init__.py").exists():
            (d / "__init__.py").write_text("")
    (tmp_path / "tfnmpc_ros" / "__init__.py").write_text("")
    return tmp_path


def test_an_upward_import_inside_a_function_is_found(graph, tmp_path):
    root = _tree(tmp_path, {
        "core/terrain/dem.py": "def f():\n    from ..guidance.ocp import X\n",
        "core/guidance/ocp.py": "X = 1\n",
    })
    _, _, problems = problems_of(graph, root)
    assert problems == ["upward import: core.terrain.dem (core.terrain) imports core.guidance.ocp (core.guidance)"]


def test_a_circle_inside_one_package_is_found(graph, tmp_path):
    root = _tree(tmp_path, {
        "core/guidance/plan.py": "from .optimum import a\n",
        "core/guidance/optimum.py": "from tfnmpc_ros.core.guidance.plan import b\n",
    })
    _, _, problems = problems_of(graph, root)
    assert problems == ["import circle: core.guidance.optimum -> core.guidance.plan -> core.guidance.optimum"]


def test_rclpy_in_core_is_found(graph, tmp_path):
    root = _tree(tmp_path, {"core/mission/leg.py": "import rclpy\n"})
    _, _, problems = problems_of(graph, root)
    assert len(problems) == 1 and "core imports rclpy" in problems[0]
