#!/usr/bin/python3
"""Makes the benchmark tables of the docs from the benchmarks' JSON (`bench_* --json FILE`).

Each JSON file is one benchmark run: {"bench", "commit", "date", "machine", "params", "results",
"checks"} (bench/bench_json.hpp). A document marks where a run's table goes with

    <!-- bench-table: FILE.json [columns=KEY,KEY,...] [where=KEY=VALUE|KEY!=VALUE ...] -->
    ... (replaced) ...
    <!-- /bench-table -->

where FILE.json is relative to bench/results/. The table has one row per result (those whose
KEY equals VALUE with `where=KEY=VALUE`, or differs from it with `where=KEY!=VALUE`; several
`where` options must all hold) and one column per key (`columns`, else every key in the order the
keys first appear; numbers to 3 significant digits), followed by a line naming the run (commit,
date, CPU, parameters, checks).

    scripts/bench_tables.py docs/performance.md README.md         # rewrite the tables
    scripts/bench_tables.py --check docs/performance.md README.md # exit 1 if one is out of date
"""
import argparse
import json
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "bench", "results")
BLOCK = re.compile(r"(<!-- bench-table: (?P<file>[^ ]+)(?P<opts>[^>]*?) -->\n)(?P<body>.*?)(<!-- /bench-table -->)", re.S)


def cell(v):
    """A value as the tables show it: floats to 3 significant digits (whole below 1e5)."""
    if v is None:
        return ""
    if isinstance(v, float):
        return "%.0f" % v if 1000 <= abs(v) < 1e5 else "%.3g" % v
    return str(v)


def render(run, columns=None, where=()):
    rows = run.get("results", [])
    for key, op, value in where:
        rows = [r for r in rows if (cell(r.get(key)) == value) == (op == "=")]
    keys = list(columns or [])
    if not keys:
        for r in rows:
            for k in r:
                if k not in keys:
                    keys.append(k)
    out = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        out.append("| " + " | ".join(cell(r.get(k)) for k in keys) + " |")
    params = ", ".join("%s=%s" % (k, cell(v)) for k, v in run.get("params", {}).items())
    m = run.get("machine", {})
    out.append("")
    out.append("`%s`, commit %s, %s, %s (%s cores); %s; checks: %s" % (
        run.get("bench"), run.get("commit"), run.get("date"), m.get("cpu"), m.get("cores"), params,
        run.get("checks")))
    return "\n".join(out) + "\n"


def update(text, where_doc):
    def sub(mo):
        path = os.path.join(RESULTS, mo.group("file"))
        try:
            with open(path) as f:
                run = json.load(f)
        except (OSError, ValueError) as e:
            sys.exit("%s: table %s: cannot read %s: %s" % (where_doc, mo.group("file"), path, e))
        columns, where = None, []
        for opt in mo.group("opts").split():
            name, _, value = opt.partition("=")
            if name == "columns":
                columns = value.split(",")
            elif name == "where" and "=" in value:
                op = "!=" if "!=" in value else "="
                key, _, val = value.partition(op)
                where.append((key, op, val))
            else:
                sys.exit("%s: table %s: unknown option %r" % (where_doc, mo.group("file"), opt))
        return mo.group(1) + render(run, columns, where) + mo.group(5)
    return BLOCK.sub(sub, text)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("docs", nargs="+", help="documents with bench-table blocks")
    ap.add_argument("--check", action="store_true", help="only check that the tables are current")
    a = ap.parse_args(argv)
    stale = []
    for doc in a.docs:
        with open(doc) as f:
            text = f.read()
        new = update(text, doc)
        if new != text:
            if a.check:
                stale.append(doc)
            else:
                with open(doc, "w") as f:
                    f.write(new)
                print("updated", doc)
    if stale:
        sys.exit("out of date (run scripts/bench_tables.py %s): %s" % (" ".join(a.docs), ", ".join(stale)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
