"""Regenerate the results tables of the README and ``docs/`` from evaluation reports.

``python -m canon tables`` reads a table spec (``docs/tables.yaml``) and rewrites every table
block of the markdown files it names from the ``summary.json`` of the reports each cell cites,
so no number in a generated table is typed by hand::

    python -m canon tables                  # rewrite the blocks from the stored reports
    python -m canon tables --check          # exit 1 if a block differs from its reports
    python -m canon tables --rerun DIR --data faust_r=data/faust_r_exact --data shrec16=data/shrec16
                                            # re-evaluate every report first, into DIR, then
                                            # build the tables from DIR and print stored vs rerun

A block in a markdown file is delimited by two comment lines; everything between them is
replaced::

    <!-- canon-table: NAME -->
    | ... the generated table ... |
    <!-- /canon-table -->

The spec (YAML) has two sections. ``reports``: a short name per report, with its folder
(``path``, a folder holding ``summary.json``), the dataset alias it is scored on (``data``,
matched with ``--data ALIAS=DIR`` when rerunning) and the ``canon.evaluation.evaluate`` arguments that
remake it (``args``, without ``--data`` / ``--out``; a report made from saved maps is remade
from its checkpoint, e.g. with ``--refine zoomout``). ``tables``: per block name, the
``file`` that holds it, a ``header`` (list of column titles) and ``rows`` (lists of cells).
A cell is text in which ``{REPORT:FIELD}`` is replaced by a value of that report's summary:
a dotted path into ``summary.json`` (``mean``, ``median``, ``flip_rate``,
``by_kind.cuts.mean`` for SHREC'16 reports) or ``pck_area`` (the mean of the PCK curve over
its thresholds). Numbers print with 2 decimals, flip rates (any field ending in
``flip_rate``) as percentages with 1, integers as they are.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEFAULT_SPEC = Path("docs/tables.yaml")
BEGIN = re.compile(r"^<!-- canon-table: (?P<name>[\w.-]+) -->\s*$")
END = "<!-- /canon-table -->"
CELL = re.compile(r"\{(?P<report>[\w.-]+):(?P<field>[\w.]+)\}")


class TableError(ValueError):
    """A spec, report or markdown block that cannot be used (names the file and the problem)."""


@dataclass(frozen=True)
class ReportSpec:
    """One report a table cites: its folder, the dataset alias it is scored on, and the
    ``canon.evaluation.evaluate`` arguments (besides ``--data`` and ``--out``) that remake it."""
    name: str
    path: Path
    data: str | None
    args: str | None


@dataclass(frozen=True)
class TableSpec:
    """One generated block: ``file`` holds ``<!-- canon-table: name -->``; header (n_cols,);
    rows: lists of n_cols cell templates."""
    name: str
    file: Path
    header: list
    rows: list


def load_spec(path) -> tuple[dict[str, ReportSpec], dict[str, TableSpec]]:
    """Read a table spec; paths in it are relative to the current folder (the repository
    root). Raises TableError naming the spec for a missing section, an unknown report in a
    cell, or a row whose length differs from the header's."""
    import yaml

    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise TableError(f"{path}: no such table spec") from None
    except yaml.YAMLError as e:
        raise TableError(f"{path}: not valid YAML ({e})") from None
    if not isinstance(raw, dict) or not {"reports", "tables"} <= set(raw):
        raise TableError(f"{path}: a table spec needs the sections 'reports' and 'tables'")
    reports = {}
    for name, r in raw["reports"].items():
        if not isinstance(r, dict) or "path" not in r:
            raise TableError(f"{path}: report {name!r} needs a 'path'")
        reports[name] = ReportSpec(name, Path(r["path"]), r.get("data"), r.get("args"))
    tables = {}
    for name, t in raw["tables"].items():
        if not isinstance(t, dict) or not {"file", "header", "rows"} <= set(t):
            raise TableError(f"{path}: table {name!r} needs 'file', 'header' and 'rows'")
        for i, row in enumerate(t["rows"]):
            if len(row) != len(t["header"]):
                raise TableError(f"{path}: table {name!r} row {i + 1} has {len(row)} cells, "
                                 f"the header {len(t['header'])}")
            for cell in row:
                for m in CELL.finditer(str(cell)):
                    if m["report"] not in reports:
                        raise TableError(f"{path}: table {name!r} cites report "
                                         f"{m['report']!r}, which 'reports' does not define")
        tables[name] = TableSpec(name, Path(t["file"]), list(t["header"]), t["rows"])
    return reports, tables


def read_report(folder) -> dict:
    """The ``summary.json`` of a report folder. Raises TableError naming the file when it is
    missing or not JSON."""
    f = Path(folder) / "summary.json"
    try:
        return json.loads(f.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise TableError(f"{f}: no such report summary (made by python -m canon.evaluate)") \
            from None
    except json.JSONDecodeError as e:
        raise TableError(f"{f}: not valid JSON ({e})") from None


def report_value(summary: dict, field: str, where: str = "summary"):
    """The value ``field`` names in a summary: a dotted path, or ``pck_area``. Raises
    TableError naming ``where`` for a field the summary lacks."""
    if field == "pck_area":
        pck = summary.get("pck") or {}
        if "fraction" not in pck:
            raise TableError(f"{where}: no PCK curve ('pck.fraction') for pck_area")
        return float(np.mean(pck["fraction"]))
    value = summary
    for key in field.split("."):
        if not isinstance(value, dict) or key not in value:
            raise TableError(f"{where}: no field {field!r}")
        value = value[key]
    return value


def format_value(field: str, value) -> str:
    """A summary value as a table prints it: flip rates as percentages (1 decimal), other
    floats with 2 decimals, integers and text as they are."""
    if isinstance(value, bool) or value is None:
        return str(value)
    if field.endswith("flip_rate"):
        return f"{100 * float(value):.1f}%"
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def render_table(table: TableSpec, reports: dict[str, ReportSpec], root=None) -> str:
    """The markdown of one table, its cells filled from the reports' summaries (read from
    ``root / report.path`` when ``root`` is given, e.g. a rerun folder)."""
    cache: dict[str, dict] = {}

    def fill(m):
        rep = reports[m["report"]]
        folder = rep.path if root is None else Path(root) / rep.path
        if rep.name not in cache:
            cache[rep.name] = read_report(folder)
        value = report_value(cache[rep.name], m["field"], where=str(folder / "summary.json"))
        return format_value(m["field"], value)

    lines = ["| " + " | ".join(map(str, table.header)) + " |",
             "|" + "---|" * len(table.header)]
    lines += ["| " + " | ".join(CELL.sub(fill, str(c)) for c in row) + " |"
              for row in table.rows]
    return "\n".join(lines)


def replace_blocks(text: str, blocks: dict[str, str], where: str) -> tuple[str, dict[str, str]]:
    """``text`` with the body of every ``canon-table`` block named in ``blocks`` replaced;
    returns (new text, {name: old body} of every block found). Raises TableError naming ``where`` for a
    block without its end line or a block opened twice."""
    out, found, lines, i = [], {}, text.split("\n"), 0
    while i < len(lines):
        m = BEGIN.match(lines[i])
        out.append(lines[i])
        i += 1
        if not m:
            continue
        name = m["name"]
        if name in found:
            raise TableError(f"{where}: table block {name!r} appears twice")
        try:
            end = next(j for j in range(i, len(lines)) if lines[j].strip() == END)
        except StopIteration:
            raise TableError(f"{where}: table block {name!r} has no '{END}' line") from None
        if any(BEGIN.match(line) for line in lines[i:end]):
            raise TableError(f"{where}: table block {name!r} is not closed before the next one")
        found[name] = "\n".join(lines[i:end])
        out.extend(blocks[name].split("\n") if name in blocks else lines[i:end])
        out.append(lines[end])
        i = end + 1
    return "\n".join(out), found


def update_files(reports, tables, root=None, write: bool = True) -> list[str]:
    """Regenerate every table block; returns the names of the blocks whose text changed.
    ``write`` False only compares (``--check``). Files are written atomically. Raises
    TableError when a spec'd block is missing from its file."""
    by_file: dict[Path, dict[str, str]] = {}
    for t in tables.values():
        by_file.setdefault(t.file, {})[t.name] = render_table(t, reports, root)
    changed = []
    for file, blocks in by_file.items():
        try:
            text = file.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise TableError(f"{file}: no such file (named by the table spec)") from None
        new, found = replace_blocks(text, blocks, str(file))
        missing = sorted(set(blocks) - set(found))
        if missing:
            raise TableError(f"{file}: no block '<!-- canon-table: {missing[0]} -->' "
                             f"(the spec puts table {missing[0]!r} there)")
        changed += [n for n, old in found.items() if n in blocks
                    and old.strip() != blocks[n].strip()]
        if write and new != text:
            tmp = file.with_name(f".{file.name}.tmp{os.getpid()}")
            tmp.write_text(new, encoding="utf-8")
            os.replace(tmp, file)
    return changed


def rerun_command(rep: ReportSpec, data_dirs: dict[str, str], out_root) -> list[str] | None:
    """The ``canon.evaluation.evaluate`` command that remakes ``rep`` into ``out_root / rep.path``, or
    None when its dataset alias has no folder in ``data_dirs`` (it is then not rerun)."""
    if rep.args is None or rep.data not in data_dirs:
        return None
    return [sys.executable, "-m", "canon.evaluate", *shlex.split(rep.args),
            "--data", data_dirs[rep.data], "--out", str(Path(out_root) / rep.path),
            "--no-progress"]


def rerun(reports, tables, data_dirs: dict[str, str], out_root) -> list[tuple[str, str]]:
    """Re-evaluate every report a table cites into ``out_root``; returns (report name, why)
    for the ones not rerun (no dataset folder given, or no ``args``). A failing evaluation
    raises TableError with its command."""
    cited = {m["report"] for t in tables.values() for row in t.rows for c in row
             for m in CELL.finditer(str(c))}
    skipped = []
    for name in sorted(cited):
        rep = reports[name]
        cmd = rerun_command(rep, data_dirs, out_root)
        if cmd is None:
            why = ("no 'args' in the spec" if rep.args is None
                   else f"no --data {rep.data}=DIR given")
            skipped.append((name, why))
            continue
        print("$", " ".join(shlex.quote(c) for c in cmd[1:]), flush=True)
        if subprocess.run(cmd).returncode != 0:
            raise TableError(f"report {name!r}: the evaluation failed: {' '.join(cmd)}")
    return skipped


def compare_reruns(reports, tables, out_root) -> list[tuple[str, str, str, str]]:
    """(report, field, stored, rerun) for every cited value, stored beside rerun, where the
    rerun report exists."""
    rows = []
    for t in tables.values():
        for row in t.rows:
            for c in row:
                for m in CELL.finditer(str(c)):
                    rep = reports[m["report"]]
                    new = Path(out_root) / rep.path
                    if not (new / "summary.json").is_file():
                        continue
                    a = report_value(read_report(rep.path), m["field"], str(rep.path))
                    b = report_value(read_report(new), m["field"], str(new))
                    rows.append((rep.name, m["field"], format_value(m["field"], a),
                                 format_value(m["field"], b)))
    return sorted(set(rows))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m canon tables",
                                description=__doc__.split("\n")[0])
    p.add_argument("--spec", type=Path, default=DEFAULT_SPEC,
                   help="table spec (default: docs/tables.yaml, run from the repository root)")
    p.add_argument("--check", action="store_true",
                   help="change nothing; exit 1 if a block differs from its reports")
    p.add_argument("--rerun", metavar="DIR", type=Path,
                   help="re-evaluate every cited report into DIR first and build the tables "
                        "from DIR (the stored reports are left as they are)")
    p.add_argument("--data", action="append", default=[], metavar="ALIAS=DIR",
                   help="the prepared dataset folder of a dataset alias of the spec "
                        "(for --rerun; repeatable)")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        reports, tables = load_spec(args.spec)
        data_dirs = {}
        for item in args.data:
            alias, sep, folder = item.partition("=")
            if not sep or not folder:
                raise TableError(f"--data wants ALIAS=DIR, got {item!r}")
            data_dirs[alias] = folder
        root = None
        if args.rerun is not None:
            skipped = rerun(reports, tables, data_dirs, args.rerun)
            for name, why in skipped:
                print(f"not rerun: {name} ({why}); its stored report is used")
            for name, why in skipped:          # tables are built from the rerun folder:
                src, dst = reports[name].path, args.rerun / reports[name].path
                dst.mkdir(parents=True, exist_ok=True)
                (dst / "summary.json").write_bytes((src / "summary.json").read_bytes())
            root = args.rerun
            print("report, field: stored -> rerun")
            for name, field, a, b in compare_reruns(reports, tables, args.rerun):
                print(f"  {name}, {field}: {a} -> {b}{'' if a == b else '   (differs)'}")
        changed = update_files(reports, tables, root, write=not args.check)
    except TableError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.check:
        if changed:
            print("tables that differ from their reports: " + ", ".join(changed),
                  file=sys.stderr)
            return 1
        print(f"all {len(tables)} tables match their reports")
        return 0
    print(f"{len(tables)} tables written" + (f"; changed: {', '.join(changed)}" if changed
                                              else "; none changed"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
