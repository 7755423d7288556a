"""The shape of the library: a flat public namespace, modules named for what they hold, one
direction of imports, and user-defined follower laws."""

import ast
import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dajax

PACKAGE = Path(dajax.__file__).resolve().parent
#: The layers, lowest first: a subpackage imports only from itself and the layers below it.
LAYERS = ("core", "model", "simulation", "tuning", "pictures", "app", "cli")


def _module_name(path: Path) -> str:
    """``model/dynamics.py`` -> ``model.dynamics``; ``cli/__init__.py`` -> ``cli``."""
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The dajax modules (dotted, below the package) that a source file imports, at any
    depth (function-level included)."""
    here = _module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
                base = [p for p in base if p]
                if node.module:
                    found.add(".".join([*base, node.module]))
                else:
                    found |= {".".join([*base, alias.name]) for alias in node.names}
            elif node.module and node.module.split(".")[0] == "dajax":
                rest = node.module.split(".")[1:]
                found |= {".".join(rest)} if rest else {alias.name for alias in node.names}
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "dajax" and len(parts) > 1:
                    found.add(".".join(parts[1:]))
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> the modules it imports, over every source file but the top ``__init__``."""
    paths = {_module_name(p): p for p in PACKAGE.rglob("*.py") if p != PACKAGE / "__init__.py"}
    modules = set(paths) | {"_version"}
    graph = {}
    for name, path in paths.items():
        graph[name] = {m for m in _imports(path) if m in modules and m != name}
    return graph


def find_cycle(graph: dict[str, set[str]]):
    """A list of modules forming an import cycle, or None."""
    state = {}

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return [*stack[stack.index(nxt) :], nxt] if nxt in stack else [node, nxt]
            if nxt not in state:
                cycle = visit(nxt, [*stack, nxt])
                if cycle:
                    return cycle
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node, [node])
            if cycle:
                return cycle
    return None


def test_no_import_cycle_in_the_package():
    graph = import_graph()
    assert {"tuning.tuner", "tuning.robust", "core.storage", "simulation.rollouts"} <= set(graph)
    assert find_cycle(graph) is None, find_cycle(graph)
    # No module imports the package itself (that is how a cycle through __init__ hides).
    for path in PACKAGE.rglob("*.py"):
        if path != PACKAGE / "__init__.py":
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and not node.module:
                    if node.level and _module_name(path).count(".") < node.level:
                        pytest.fail(f"{path} imports from the package itself")
                if isinstance(node, ast.ImportFrom) and node.module == "dajax":
                    pytest.fail(f"{path} imports from the package itself")


def upward_imports(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """The (module, imported module) pairs in which a layer imports from a layer above it."""

    def layer(name: str) -> int:
        return LAYERS.index(name.split(".")[0])

    return sorted(
        (name, dep)
        for name, deps in graph.items()
        for dep in deps
        if name.split(".")[0] in LAYERS and dep.split(".")[0] in LAYERS and layer(dep) > layer(name)
    )


def test_imports_run_one_way_across_the_layers():
    """Each subpackage imports only from itself and the layers below it (LAYERS)."""
    graph = import_graph()
    assert {name.split(".")[0] for name in graph} == {*LAYERS, "_version"}
    assert upward_imports(graph) == []
    # the check sees an import that climbs a layer, and allows one that goes down
    assert upward_imports({"model.gains": {"tuning.costs", "core._pytree"}}) == [
        ("model.gains", "tuning.costs")
    ]


def test_the_numpy_oracle_is_outside_the_package_and_imports_nothing_of_it():
    assert not (PACKAGE / "reference.py").exists()
    oracle = Path(__file__).resolve().parent / "numpy_reference.py"
    tree = ast.parse(oracle.read_text())
    imported = {
        alias.name.split(".")[0]
        for node in ast.walk(tree)
        if isinstance(node, ast.Import)
        for alias in node.names
    } | {
        node.module.split(".")[0]
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module
    }
    assert "dajax" not in imported and "numpy" in imported


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    # a function-level import counts
    source = "def f():\n    from .tuning import tune\n"
    tree = ast.parse(source)
    node = next(n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom))
    assert node.level == 1 and node.module == "tuning"


def test_public_names_are_flat_and_modules_never_share_a_function_name():
    for name in dajax.__all__:
        assert hasattr(dajax, name), name
    for name in (
        "rollout", "cost", "cost_terms", "tune", "sweep", "robust_tune", "sample_systems",
        "evaluate_on_plants", "objective", "robust_objective", "initial_state", "TuneResult",
        "SweepResult", "PlantReport", "TuneCheckpoint", "SweepCheckpoint", "Trajectory",
        "FOLLOWER_LAWS",
    ):  # fmt: skip
        assert name in dajax.__all__, name
        assert callable(getattr(dajax, name)) or isinstance(getattr(dajax, name), dict)
    modules = {p.stem for p in PACKAGE.rglob("*.py")} | {
        p.name for p in PACKAGE.iterdir() if p.is_dir()
    }
    assert not modules & set(dajax.__all__), modules & set(dajax.__all__)


def test_no_pickle_in_the_package():
    for path in PACKAGE.glob("*.py"):
        assert "pickle" not in path.read_text(), path.name


# A follower law written by a user from public parts only: the paper's position/position law
# (tau_a = H_a J_a^-1 P* + b_a), in the same operations as the built-in one.
def my_position_law(model, gains, w_d, v, m):
    H_a, b_a = dajax.follower_dynamics(model, m.q_a, m.qd_a)
    J_a = dajax.pose_jacobian(model.follower.lengths, m.q_a)
    J_c = dajax.contact_jacobian(model, m.q_b)
    dx = dajax.contact_offset(model, m.q_a, m.q_b)
    dxd = jnp.sum(J_a * m.qd_a, axis=-1) - jnp.sum(J_c * m.qd_b, axis=-1)
    P = -gains.K_pf * (model.K_pp * dx - w_d) - gains.K_df * model.K_pp * dxd
    fb = jnp.sum(H_a * jnp.linalg.solve(J_a, P), axis=-1)
    return fb + b_a, fb


@pytest.mark.slow
def test_a_user_law_equal_to_a_built_in_one_gives_its_trajectory():
    scheme = "position_position"
    system, gains = dajax.paper_system(scheme), dajax.paper_gains("underdamped", scheme)
    scenario = dajax.paper_scenario(horizon=0.3, motion_time=0.3)
    built_in = dajax.rollout(system, gains, scenario, scheme)
    # The table's own entry, passed as a callable, is the built-in exactly.
    same = dajax.rollout(system, gains, scenario, dajax.FOLLOWER_LAWS[scheme])
    for field, a, b in zip(dajax.Trajectory._fields, built_in, same):
        np.testing.assert_array_equal(a, b, err_msg=field)
    # A law written from the public parts agrees to rounding (its 3x3 solve is LAPACK's,
    # the built-in's a closed form).
    mine = dajax.rollout(system, gains, scenario, my_position_law)
    for field, a, b in zip(dajax.Trajectory._fields, built_in, mine):
        scale = max(1.0, float(np.max(np.abs(np.asarray(a, float)))))
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * scale, err_msg=field)
    # ... and it tunes like any scheme.
    objective = dajax.objective(system, scenario, my_position_law)
    value, grad = jax.jit(jax.value_and_grad(lambda g: objective(g)[0]))(gains)
    np.testing.assert_allclose(value, dajax.cost(built_in, w_d=scenario.w_d), rtol=1e-9)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(grad))


def test_bad_follower_laws_are_refused():
    system, gains, scenario = (
        dajax.paper_system(),
        dajax.paper_gains("critical"),
        dajax.paper_scenario(),
    )
    for bad in ("hybrid", 3, None):
        with pytest.raises(ValueError, match="unknown scheme"):
            dajax.rollout(system, gains, scenario, bad)

    @dataclasses.dataclass
    class Law:  # (a plain dataclass: unhashable, so jit could not key a rollout on it)
        scale: float

        def __call__(self, model, gains, w_d, v, m):
            return my_position_law(model, gains, w_d, v, m)

    with pytest.raises(ValueError, match="follower law must be hashable.*instance of Law"):
        dajax.rollout(system, gains, scenario, Law(1.0))
    # (the field itself is not compiled: it takes such a law, and equals the function's)
    x0 = dajax.initial_state(system, scenario).x
    fields = [
        dajax.closed_loop_field(system, gains, scenario, law)(0.1, x0)
        for law in (Law(1.0), my_position_law)
    ]
    np.testing.assert_array_equal(*fields)


@pytest.mark.slow
def test_initial_state_is_the_first_row_of_a_rollout():
    for scheme in ("force_position", "position_position"):
        # (the move of the user-law test above, whose position_position rollout is reused)
        system, scenario = (
            dajax.paper_system(scheme),
            dajax.paper_scenario(horizon=0.3, motion_time=0.3),
        )
        start = dajax.initial_state(system, scenario)
        tr = dajax.rollout(system, dajax.paper_gains("critical", scheme), scenario, scheme)
        np.testing.assert_array_equal(
            start.x, np.concatenate([tr.q_a[0], tr.qd_a[0], tr.q_b[0], tr.qd_b[0]])
        )
        np.testing.assert_array_equal(start.q_ref_start, tr.q_ref[0])
        np.testing.assert_allclose(start.q_ref_end, tr.q_ref[-1], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="out of reach"):
        dajax.initial_state(dajax.paper_system(), dajax.paper_scenario(x_end=(5.0, 0.0, 0.0)))


#: The most lines a source file and a function of the package may have (data tables aside:
#: none is longer today).
MAX_FILE_LINES, MAX_FUNCTION_LINES = 500, 80


def long_parts(source: str, name: str) -> list[str]:
    """The file ``name`` if ``source`` is over MAX_FILE_LINES, and each function in it over
    MAX_FUNCTION_LINES (its docstring included)."""
    found = [f"{name}: {source.count(chr(10))} lines"] * (source.count("\n") > MAX_FILE_LINES)
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            lines = node.end_lineno - node.lineno + 1
            if lines > MAX_FUNCTION_LINES:
                found.append(f"{name}:{node.lineno} {node.name}: {lines} lines")
    return found


def test_no_source_file_or_function_is_long():
    found = [
        part
        for path in sorted(PACKAGE.rglob("*.py"))
        for part in long_parts(path.read_text(), str(path.relative_to(PACKAGE)))
    ]
    assert found == []
    # and the check sees a long function and a long file
    body = "def f():\n" + "    x = 1\n" * MAX_FUNCTION_LINES
    assert long_parts(body, "a.py") == ["a.py:1 f: 81 lines"]
    assert long_parts("x = 1\n" * (MAX_FILE_LINES + 1), "b.py") == ["b.py: 501 lines"]


def test_every_test_module_keeps_a_test_in_the_fast_tier(request):
    """``pytest -m "not slow"``, the fast tier, runs a test of every module: of the tests this
    session collected (those that ``-m`` or ``-k`` deselected too), each module has one that
    is not marked ``slow``. (A full run, as CI's, checks every module.)"""
    from conftest import DESELECTED

    items = [*request.session.items, *request.session.stash.get(DESELECTED, [])]
    modules = {item.path.name for item in items}
    fast = {item.path.name for item in items if item.get_closest_marker("slow") is None}
    assert modules - fast == set(), f"modules whose every test is slow: {sorted(modules - fast)}"
    assert len(modules) >= 1 and "test_api.py" in fast
