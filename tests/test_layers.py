"""The packages are layers that import one way: smpl_layer <- synth <- train <- tools
(typed_config, the configuration converter of synth and train, imports none of them).

Every import statement of every module is read (ast, so imports inside functions count
too) and resolved to an absolute module name; a layer that reaches the wrong way fails
with the file, the line and the import.
"""
import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIBRARIES = ("smpl_layer", "synth", "train")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path):
    """(line, absolute module name) of each import in ``path``; ``from a import b`` gives a and a.b."""
    package = module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            yield node.lineno, module
            for alias in node.names:
                yield node.lineno, f"{module}.{alias.name}"


def modules(package: str):
    return sorted((ROOT / package).rglob("*.py"))


def within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def violations(package: str, allowed, forbidden):
    """Imports of ``package``'s modules that fall under a forbidden prefix and no allowed one."""
    bad = []
    for path in modules(package):
        for line, name in imports(path):
            if any(within(name, f) for f in forbidden) and not any(within(name, a) for a in allowed):
                bad.append(f"{path.relative_to(ROOT)}:{line}: imports {name}")
    return sorted(set(bad))


RULES = {
    "typed_config": ((), ("smpl_layer", "synth", "train", "tools")),
    "smpl_layer": ((), ("torch", "synth", "train", "tools")),
    "synth": ((), ("train", "tools")),
    "train/model": (("train.model",), ("train", "synth", "tools", "h5py")),
    # the data pipeline takes the data section (train.data.config), never the whole run config
    "train/data": ((), ("train.config", "train.tasks.spec", "train.engine", "tools")),
    "train": ((), ("tools",)),
}


@pytest.mark.parametrize("package", sorted(RULES))
def test_layer_imports_point_one_way(package):
    allowed, forbidden = RULES[package]
    assert not violations(package, allowed, forbidden)


def test_the_reader_sees_every_kind_of_import(tmp_path, monkeypatch):
    """The check is only as good as its reader: relative, nested and aliased imports all resolve."""
    pkg = tmp_path / "train" / "model"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .. import data\n")
    (pkg / "net.py").write_text(
        "import torch as t\n"
        "from ..config import RunConfig\n"
        "def f():\n"
        "    from synth import shards\n"
        "    import h5py\n"
    )
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    found = {name for _, name in imports(pkg / "net.py")}
    assert {"torch", "train.config", "train.config.RunConfig", "synth", "synth.shards", "h5py"} <= found
    assert "train.data" in {name for _, name in imports(pkg / "__init__.py")}
    bad = violations("train/model", *RULES["train/model"])
    assert {b.split(": imports")[0] for b in bad} == {
        "train/model/__init__.py:1", "train/model/net.py:2", "train/model/net.py:4", "train/model/net.py:5"}


def test_packages_exist():
    """A renamed package would make the rules above vacuous."""
    for package in list(LIBRARIES) + ["tools", "train/model", "train/data"]:
        assert len(modules(package)) >= 3, package
    assert modules("typed_config")
    for name in ("train.config", "train.tasks.spec", "train.engine"):  # what train/data may not import
        assert (ROOT / (name.replace(".", "/") + ".py")).exists() or (ROOT / name.replace(".", "/")).is_dir(), name
