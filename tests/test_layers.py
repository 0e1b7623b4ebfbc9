"""The package's layering: import-linter contracts (pyproject.toml) and no import placed in a
function to get round them, besides the heavy libraries' modules."""
import ast
from pathlib import Path

from importlinter.cli import lint_imports

REPO = Path(__file__).resolve().parents[1]

#: mapexrl modules that may be imported inside a function: they load torch and SB3 (seconds),
#: or select matplotlib's Agg backend, which a notebook user's session must not get by accident
LAZY_OK = {"mapexrl.prediction.ensemble", "mapexrl.rl.agents", "mapexrl.rl.training", "mapexrl.rl.plus",
           "mapexrl.viz"}
#: owned by the study-interface work (its lazy imports point down the layers: the contract holds)
NOT_CHECKED = {"mapexrl/user_study.py"}


def test_import_contracts_hold():
    assert lint_imports(config_filename=str(REPO / "pyproject.toml"), no_cache=True) == 0


def _absolute(module_path: Path, node: ast.ImportFrom) -> str:
    parts = list(module_path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    base = parts[:len(parts) - node.level + (1 if module_path.name == "__init__.py" else 0)] \
        if node.level else []
    return ".".join(base + ([node.module] if node.module else []))


def _is_module(name: str) -> bool:
    path = REPO.joinpath(*name.split("."))
    return path.with_suffix(".py").exists() or (path / "__init__.py").exists()


def function_level_imports() -> list[tuple[str, int, str]]:
    found = []
    for path in sorted((REPO / "mapexrl").rglob("*.py")):
        rel = str(path.relative_to(REPO))
        if rel in NOT_CHECKED:
            continue
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                targets = []
                if isinstance(node, ast.ImportFrom):
                    mod = _absolute(path, node)
                    targets = [f"{mod}.{a.name}" if _is_module(f"{mod}.{a.name}") else mod
                               for a in node.names]
                elif isinstance(node, ast.Import):
                    targets = [a.name for a in node.names]
                found += [(rel, node.lineno, t) for t in targets if t.startswith("mapexrl")]
    return found


def test_no_function_level_imports_of_the_package():
    bad = [f for f in function_level_imports() if f[2] not in LAZY_OK]
    assert not bad, bad
    # the scan sees the lazy imports there are
    assert {t for _, _, t in function_level_imports()} >= {"mapexrl.rl.agents",
                                                          "mapexrl.prediction.ensemble"}
