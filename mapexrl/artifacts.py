"""Where artifacts live and how they are written: weights paths, content hashes, the code
version, atomic writes.

Every path of a committed weights file is built here, once; nothing here imports torch.

| artifact | path |
|---|---|
| learned ensemble | ``weights/predictor/`` (``manifest.json``, ``member_k/weights.pt``) |
| building-held-out ensembles | ``weights/predictor_held_out/<building>/`` |
| trained policies | ``weights/policies/<variant>/policy.pt`` (or ``<policy_dir>/<variant>/policy.pt``) |
"""
from __future__ import annotations

import ast
import functools
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Callable, Sequence

from . import __version__
from .config import REPO_ROOT

WEIGHTS_ROOT = REPO_ROOT / "weights"
#: the committed learned ensemble
PREDICTOR_WEIGHTS = WEIGHTS_ROOT / "predictor"
#: one ensemble per test building, trained without any floor of it (the leakage check)
HELD_OUT_ROOT = WEIGHTS_ROOT / "predictor_held_out"
#: the committed trained policies, one folder per variant
POLICY_ROOT = WEIGHTS_ROOT / "policies"
#: File name of a trained policy (an SB3 policy without optimizer state: what evaluation loads).
POLICY_FILE = "policy.pt"


def policy_path(variant: str, policy_dir: str | os.PathLike | None = None) -> Path:
    """``<policy_dir>/<variant>/policy.pt``; the committed policy when ``policy_dir`` is None."""
    return Path(policy_dir or POLICY_ROOT) / variant / POLICY_FILE


def held_out_dir(building: str) -> Path:
    """Weights folder of the ensemble trained without building ``building``."""
    return HELD_OUT_ROOT / str(building)


def ensemble_files(folder: str | os.PathLike) -> list[Path]:
    """The files an ensemble's predictions depend on: its manifest and every member's weights."""
    folder = Path(folder)
    return [folder / "manifest.json", *sorted(folder.glob("member_*/weights.pt"))]


@functools.lru_cache(maxsize=64)
def _file_sha(path: str, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]


def content_sha(paths: Sequence[Path]) -> str:
    """Short content hash of some files ("" when none exists); one file: its own sha256[:12]."""
    parts = [_file_sha(str(p), p.stat().st_mtime_ns, p.stat().st_size) for p in paths if p.is_file()]
    if not parts:
        return ""
    if len(parts) == 1:
        return parts[0]
    return hashlib.sha256("".join(parts).encode()).hexdigest()[:12]


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str)):
            node.body = body[1:] or [ast.Pass()]
    return tree


@functools.lru_cache(maxsize=512)
def _code_sha(path: str, mtime_ns: int, size: int) -> str:
    src = Path(path).read_bytes()
    try:
        tree = _strip_docstrings(ast.parse(src))
    except SyntaxError:
        return hashlib.sha256(src).hexdigest()[:16]
    return hashlib.sha256(ast.dump(tree).encode()).hexdigest()[:16]


def code_sha(path: str | os.PathLike) -> str:
    """Hash of what a file does: for Python, its syntax tree without comments, docstrings or
    layout (an edit of the documentation leaves it alone); other files, their bytes."""
    p = Path(path)
    st = p.stat()
    if p.suffix == ".py":
        return _code_sha(str(p), st.st_mtime_ns, st.st_size)
    return _file_sha(str(p), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=1)
def import_graph():
    """:mod:`grimp`'s import graph of the ``mapexrl`` package (import-linter's graph builder),
    built once per process."""
    import grimp
    return grimp.build_graph("mapexrl", cache_dir=None)


def module_closure(modules: Sequence[str]) -> set[str]:
    """The given ``mapexrl`` modules, every ``mapexrl`` module they import in turn (at module
    level or in a function), and the packages that hold them (their ``__init__`` runs first)."""
    graph = import_graph()
    named = {m for m in modules if m in graph.modules}
    out = set(named) | {"mapexrl"}
    for m in named:
        out |= graph.find_upstream_modules(m)
    out |= {".".join(m.split(".")[:i]) for m in set(out) for i in range(1, m.count(".") + 1)}
    return out


def module_file(module: str) -> Path:
    """The source file of a ``mapexrl`` module or package."""
    rel = Path(*module.split("."))
    f = REPO_ROOT / rel.with_suffix(".py")
    return f if f.exists() else REPO_ROOT / rel / "__init__.py"


#: the modules whose import closure an episode's result depends on: the evaluation, and the
#: class a committed SAC/PPO policy file names by pickle (read by name, so no import shows it)
EPISODE_MODULES = ("mapexrl.evaluation", "mapexrl.rl.extractor")


def library_sha() -> str:
    """Short hash of the library code an episode runs and of the library's data: the files of
    :data:`EPISODE_MODULES`' import closure (:func:`module_closure`) by :func:`code_sha`, and
    ``mapexrl/data``. A module the evaluation never imports (reports, effects, the pipeline, the
    training loops) does not move it, nor does a commit that leaves the library alone, nor an
    edit of comments or docstrings (unlike :func:`code_version`)."""
    root = REPO_ROOT / "mapexrl"
    code = {module_file(m) for m in module_closure(EPISODE_MODULES)}
    data = {p for p in (root / "data").rglob("*") if p.is_file() and "__pycache__" not in p.parts}
    h = hashlib.sha256()
    for f in sorted(code | data):
        h.update(str(f.relative_to(root)).encode())
        h.update(code_sha(f).encode())
    return h.hexdigest()[:12]


def code_version() -> str:
    """``git describe`` of the repository (with ``-dirty``), or the package version."""
    try:
        res = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=REPO_ROOT,
                             capture_output=True, text=True, timeout=10)
        if res.returncode == 0 and res.stdout.strip():
            return res.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return __version__


def atomic_write(path: str | os.PathLike, write: Callable[[str], object]) -> None:
    """Write ``path`` all at once: ``write(tmp)`` fills a temporary file beside it, which then
    replaces ``path`` (``os.replace``); an interrupted write leaves the old file or none."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; results are shared files
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """:func:`atomic_write` of a text file."""
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))
