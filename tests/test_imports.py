"""The dependency direction of DESIGN.md, read from the import statements."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "fapkit"

# package -> subpackages it must never import
FORBIDDEN = {
    "io": {"face", "render", "speech", "video", "cli"},
    "speech": {"render", "video", "cli"},
    "video": {"render", "speech", "cli"},
    "face": {"render", "speech", "video", "cli", "io.fba"},
    "render": {"speech", "video", "cli"},
}
CORE = {"spec", "stream", "fapu", "errors", "_tables"}


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    rel_pkg = path.relative_to(PKG).parts[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("fapkit."):
                    yield a.name[len("fapkit."):]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(rel_pkg[: len(rel_pkg) - node.level + 1])
                mod = ".".join(base + ([node.module] if node.module else []))
                names = [mod + "." + a.name if mod else a.name for a in node.names] if not node.module else [mod]
                yield from names
            elif node.module and node.module.startswith("fapkit."):
                yield node.module[len("fapkit."):]


def test_dependency_direction():
    bad = []
    for path in PKG.rglob("*.py"):
        parts = path.relative_to(PKG).parts
        top = parts[0] if len(parts) > 1 else path.stem
        for target in _imports(path):
            if top in CORE and target.split(".")[0] not in CORE | {""}:
                bad.append(f"{path.relative_to(PKG)} (core) imports {target}")
            for forbidden in FORBIDDEN.get(top, ()):
                if target == forbidden or target.startswith(forbidden + "."):
                    bad.append(f"{path.relative_to(PKG)} imports {target}")
    assert bad == []


def test_core_import_needs_no_optional_dependency():
    import subprocess
    import sys
    code = ("import sys, fapkit; fapkit.FapSequence; "
            "bad = [m for m in ('torch', 'av', 'moderngl') if m in sys.modules]; "
            "sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
