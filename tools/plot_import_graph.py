"""Draw the import graph of the package: docs/img/import_graph.png (one box per room with
its modules, one arrow per room-to-room dependency, thicker for more imports, upper rooms
on top).

    python3 tools/plot_import_graph.py [--out docs/img/import_graph.png]

Needs grimp (installed with import-linter, the ``test`` extra) and Graphviz's ``dot``.
It also reports every import loop between modules and every import that points upwards
(against the layers of .importlinter); it exits 1 if there is one.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
#: rooms from the top; rooms of one row must not import each other
LAYERS = [["cli"], ["api"], ["check", "study", "verification"], ["touchdown"], ["coupling"],
          ["lander", "mpm", "io"], ["config"], ["contact", "materials", "data", "console"]]
ROLE = {"cli": "argument parsing", "api": "Python interface of a run", "console": "log lines, Warp start", "check": "regolith check", "study": "many runs", "verification": "test problems",
        "touchdown": "one run of one case", "coupling": "footpad-soil contact", "lander": "rigid lander, struts",
        "mpm": "MPM solver", "io": "files and plots", "config": "input files", "contact": "rigid-ground laws",
        "materials": "constitutive laws", "data": "built-in inputs"}


def room_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "import_graph.png")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    g = grimp.build_graph("regolith_sim")
    level = {r: i for i, row in enumerate(LAYERS) for r in row}
    edges: dict[tuple[str, str], int] = {}
    problems = []
    for m in sorted(g.modules):
        for dep in g.find_modules_directly_imported_by(m):
            ra, rb = room_of(m), room_of(dep)
            if ra == rb or ra in ("__init__", "_version"):
                continue
            if rb in ("__init__", "_version"):  # the package's __version__
                continue
            edges[(ra, rb)] = edges.get((ra, rb), 0) + 1
            if level[ra] >= level[rb]:
                problems.append(f"upward or sideways import: {m} -> {dep}")
    for m in sorted(g.modules):  # module-level loops: a module reachable from one it imports
        for dep in g.find_modules_directly_imported_by(m):
            if dep != m and g.chain_exists(importer=dep, imported=m):
                problems.append(f"import loop: {m} -> {dep} -> ... -> {m}")
    lines = ["digraph G {", "  rankdir=TB; nodesep=0.3; ranksep=0.5;",
             '  node [shape=box, style="rounded,filled", fontname="Helvetica", fontsize=10];',
             '  edge [color="#555555", arrowsize=0.7];']
    for i, row in enumerate(LAYERS):
        for r in row:
            mods = sorted(x.split(".")[-1] for x in g.modules if room_of(x) == r and x.count(".") == 2)
            head = f"{r}/" if mods or r == "data" else f"{r}.py"
            body, line = [], ""
            for m in mods:
                if line and len(line) + len(m) > 34:
                    body.append(line.rstrip(", "))
                    line = ""
                line += m + ", "
            if line:
                body.append(line.rstrip(", "))
            label = "<<b>" + head + "</b><br/><i>" + ROLE[r] + "</i>" + "".join(
                '<br/><font point-size="8">' + b + "</font>" for b in body) + ">"
            fill = "#dbe8fa" if i < 3 else "#e3f2dc"
            lines.append(f'  "{r}" [label={label}, fillcolor="{fill}"];')
        lines.append("  { rank=same; " + " ".join(f'"{r}"' for r in row) + " }")
    for (ra, rb), n in sorted(edges.items()):
        lines.append(f'  "{ra}" -> "{rb}" [penwidth={0.8 + min(n, 12) / 6:.2f}];')
    lines.append("}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run(["dot", "-Tpng", "-Gdpi=90", "-o", str(a.out)], input="\n".join(lines).encode(), check=True)
    print(f"{a.out}: {len(edges)} room-to-room dependencies")
    for p in problems:
        print(p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
