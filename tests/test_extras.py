"""A command whose install extra is missing names the extra (exit 2, no traceback); the core commands still run.

torch and cv2 are blocked in a subprocess (``sys.modules[name] = None`` makes their import
fail as if they were not installed), so the check needs no second environment.
"""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = "import sys; sys.modules.update({m: None for m in ('torch', 'cv2')}); from tools.cli import main; "


def _run(args, cwd):
    code = BLOCK + f"sys.exit(main({list(args)!r}))"
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


def test_missing_extra_is_named(tmp_path):
    commands = (["train", "--config", "keypoint_mocap"], ["eval", "x.pt", "d"], ["export", "x.pt", "--onnx", "x.onnx"])
    for command in commands:
        r = _run(command, tmp_path)
        assert r.returncode == 2, (command, r.stderr)
        assert f"xformer {command[0]}: needs the 'train' extra" in r.stderr
        assert "pip install 'xformer-mocap[train]'" in r.stderr and "Traceback" not in r.stderr


def test_core_commands_run_without_torch(tmp_path):
    r = _run(["generate", "--out", str(tmp_path / "d"), "--num-samples", "16", "--workers", "1", "--quiet",
              "vertices=none"], tmp_path)
    assert r.returncode == 0, r.stderr
    r = _run(["verify", str(tmp_path / "d")], tmp_path)
    assert r.returncode == 0 and "OK" in r.stdout, r.stdout + r.stderr
    r = _run(["info", "open"], tmp_path)
    assert r.returncode == 0 and "keypoint sets" in r.stdout, r.stderr


def test_render_option_without_its_extra_fails_before_any_work(tmp_path):
    """cv2 is missing in the main process only, so a check left to the workers would let the run succeed."""
    out = tmp_path / "d"
    r = _run(["generate", "--out", str(out), "--num-samples", "16", "--workers", "1", "--quiet", "images=rgb"],
             tmp_path)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "xformer generate: needs the 'render' extra (cv2 is not installed)" in r.stderr, r.stderr
    assert "pip install 'xformer-mocap[render]'" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists() or not list(out.glob("shard-*")), sorted(p.name for p in out.iterdir())


#: import name -> distribution name, where they differ
DISTRIBUTION = {"OpenGL": "PyOpenGL", "PIL": "Pillow", "cv2": "opencv-python-headless", "yaml": "pyyaml"}


def _third_party_imports():
    """{top-level module: packages importing it} over the project's packages (static, every import)."""
    import ast

    own = {"smpl_layer", "synth", "train", "tools", "typed_config"}
    found = {}
    for pkg in own:
        for f in (ROOT / pkg).rglob("*.py"):
            for n in ast.walk(ast.parse(f.read_text())):
                if isinstance(n, ast.Import):
                    names = [a.name for a in n.names]
                elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
                    names = [n.module]
                else:
                    continue
                for m in names:
                    top = m.split(".")[0]
                    if top not in sys.stdlib_module_names and top not in own:
                        found.setdefault(top, set()).add(pkg)
    return found


def test_every_imported_module_is_declared():
    import configparser
    import re

    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    req = lambda text: {re.split(r"[<>=!~ ]", ln.strip())[0].lower() for ln in text.strip().splitlines()}  # noqa
    core = req(cfg["options"]["install_requires"])
    extras = {k: req(v) for k, v in cfg["options.extras_require"].items()}
    from tools.cli import EXTRA_OF_MODULE

    for module in _third_party_imports():
        dist = DISTRIBUTION.get(module, module).lower()
        where = ["core"] * (dist in core) + [k for k, v in extras.items() if dist in v]
        assert where, f"{module} ({dist}) is imported but declared nowhere in setup.cfg"
        if dist not in core:  # a command that misses it names the extra that brings it
            assert EXTRA_OF_MODULE.get(module) in where, (module, where)
