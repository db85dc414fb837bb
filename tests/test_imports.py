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


#: Layers that make or use streams and faces; they reach ``io`` only for feature-point files
#: (``io.fdp``) and through the registry (``read``/``write``/``open_writer``), never a codec.
IO_USERS = {"face", "speech", "video", "render", "validate", "plot"}
IO_ALLOWED = ("io.fdp", "io.registry")


def _io_names(code: str, rel_pkg: tuple):
    """Every ``fapkit.io`` name the module ``code`` (in package ``rel_pkg``, e.g. ``("render",)``)
    imports, in full (``io.registry.open_writer``)."""
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.Import):
            mods = [a.name[len("fapkit."):] for a in node.names if a.name.startswith("fapkit.")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(rel_pkg[: len(rel_pkg) - node.level + 1])
                mod = ".".join(base + ([node.module] if node.module else []))
            elif node.module and node.module.startswith("fapkit"):
                mod = node.module[len("fapkit."):] if node.module != "fapkit" else ""
            else:
                continue
            mods = [f"{mod}.{a.name}" if mod else a.name for a in node.names]
        else:
            continue
        yield from (m for m in mods if m == "io" or m.startswith("io."))


def test_producers_and_consumers_use_io_only_through_the_registry_and_fdp():
    bad = []
    for path in PKG.rglob("*.py"):
        parts = path.relative_to(PKG).parts
        top = parts[0] if len(parts) > 1 else path.stem
        if top not in IO_USERS:
            continue
        for name in _io_names(path.read_text(encoding="utf-8"), parts[:-1]):
            if not any(name == a or name.startswith(a + ".") for a in IO_ALLOWED):
                bad.append(f"{path.relative_to(PKG)} imports {name}")
    assert bad == []


def test_the_io_rule_sees_the_import_forms():
    code = ("from ..io import fba\nfrom ..io.registry import open_writer\nfrom .. import io\n"
            "import fapkit.io.fap_text\nfrom ..io.fdp import read_fdp\nfrom . import io as vio\n"
            "from fapkit.io import registry\n")
    assert sorted(_io_names(code, ("video",))) == [
        "io", "io.fap_text", "io.fba", "io.fdp.read_fdp", "io.registry", "io.registry.open_writer"]


def test_core_import_needs_no_optional_dependency():
    import subprocess
    import sys
    code = ("import sys, fapkit; fapkit.FapSequence; "
            "bad = [m for m in ('torch', 'av', 'moderngl') if m in sys.modules]; "
            "sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
