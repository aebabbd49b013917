"""The reference stays readable: short docs and module docstrings, no lab notes in code, no import cycles."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("msgs", "onboard", "fleet", "sim_hil", "models", "fuzz", "ros2face")
DOC_LIMIT = 12_000  # bytes
GENERATED_DOCS = {"configuration.md"}
DOCSTRING_LINES = 25
LAB_NOTES = re.compile(r"issue [0-9]|/tmp script|look\)")


def package_files() -> dict[str, Path]:
    """{dotted module name: path} of every module of the packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def test_every_reference_doc_reads_in_one_sitting():
    sizes = {p.name: p.stat().st_size for p in (ROOT / "docs").rglob("*.md") if p.name not in GENERATED_DOCS}
    assert sizes and {n: s for n, s in sizes.items() if s >= DOC_LIMIT} == {}


def test_module_docstrings_are_short_and_code_carries_no_lab_notes():
    long_docs, notes = {}, []
    for name, path in package_files().items():
        text = path.read_text()
        doc = ast.get_docstring(ast.parse(text), clean=False) or ""
        if len(doc.splitlines()) > DOCSTRING_LINES:
            long_docs[name] = len(doc.splitlines())
        notes += [f"{name}:{i}" for i, line in enumerate(text.splitlines(), 1) if LAB_NOTES.search(line)]
    assert long_docs == {} and notes == []


def imports_of(path: Path, modules: dict[str, Path]) -> set[str]:
    """The package modules `path` imports at any level (functions and TYPE_CHECKING blocks included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in found if m in modules}


def test_no_two_files_of_the_packages_import_each_other_even_indirectly():
    modules = package_files()
    graph = {name: imports_of(path, modules) - {name} for name, path in modules.items()}
    # a package's __init__ re-exporting its submodules is not a cycle between files
    graph = {n: {d for d in deps if not n.startswith(d + ".")} for n, deps in graph.items()}
    cycles = []
    for start in graph:  # every cycle through `start`: a depth-first walk back to it
        stack, seen = [(start, (start,))], set()
        while stack:
            node, path = stack.pop()
            for nxt in graph[node]:
                if nxt == start:
                    cycles.append(" -> ".join((*path, start)))
                elif nxt not in seen and nxt > start:  # each cycle found once, from its smallest module
                    seen.add(nxt)
                    stack.append((nxt, (*path, nxt)))
    assert cycles == []
