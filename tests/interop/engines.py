#!/usr/bin/env python3
"""Runs a grasp query file in Spark (PySpark, local mode) and DuckDB over a workspace's Parquet
folders and compares both results with what `grasp sql` printed for the same query.

Usage: engines.py WORKSPACE GRASP_OUTPUT [GRASP_OUTPUT ...] [--query FILE] [--engines spark,duckdb]

- WORKSPACE: a grasp workspace. Each table is read straight from the shared-filesystem layout,
  as any engine on a cluster would: `stages/<output>/MANIFEST.json` names the committed version,
  whose `<version>/<table>/part-*.parquet` files are that output's rows; a table name (`matches`)
  is the union of every output whose manifest lists it, as `grasp sql` registers it.
- GRASP_OUTPUT: `grasp sql --file QUERY --format csv` or `--format json` output (JSON lines,
  nulls left out, as arrow's writer does), told apart by the first character. Give both to
  check both formats.
- --query: default `sql/heatmap.sql` of this repository (the report's heatmap query).

The heatmap query calls none of grasp's UDFs (pipeline/sql/src/udf.rs): the IoU and angle
difference it thresholds are columns the `evaluate` stage already computed (`matches.iou`,
`matches.angle_diff_deg`), so the whole query is standard SQL over those columns and runs in
the other engines unchanged but for three dialect substitutions, made by this script on the
query text (each must match, else the script stops: a changed query file is noticed):

1. `FROM (VALUES (…), …)` gets `AS v(column1, column2)`: DataFusion names VALUES columns
   column1, column2, …; Spark names them col1, col2, and DuckDB col0, col1.
2. `make_array(…)` → Spark `array(…)`, DuckDB `list_value(…)`.
3. `array_element(a, i)` → Spark `element_at(a, i)`, DuckDB `list_extract(a, i)` (all 1-based).

Nothing else changes: the literals keep their types (`0.05` is DECIMAL(3,2) in Spark and DuckDB,
DOUBLE in DataFusion, so `t_iou` comes back as a decimal there and is compared as a float).

Comparison: same columns, same number of rows, in the same order (the query's ORDER BY is over
its key columns, so the order is total); strings, integers and NULLs exactly; floats exactly or
within a relative tolerance of 1e-9, and the summary counts which. Spark runs with its defaults
(Spark 4: ANSI mode on) but for `local[2]`, no UI, UTC and 2 shuffle partitions.

Prints a JSON summary on stdout. Exit status: 0 when every engine agrees with every grasp
output, 1 when one does not (the summary says where), 2 on a usage error, 3 (and a message on
stderr) when pyspark, duckdb or Java is missing.
Needs: python3 -m pip install pyspark duckdb, and Java 17+ (`apt-get install openjdk-17-jre-headless`).
"""

import argparse
import csv
import decimal
import glob
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

MISSING_MODULES = 3
INSTALL = "python3 -m pip install pyspark duckdb (and Java 17+: apt-get install openjdk-17-jre-headless)"
REL_TOL = 1e-9
ENGINES = ("spark", "duckdb")

try:
    import duckdb
    import pyspark
    from pyspark.sql import SparkSession
except ImportError as e:
    print(f"engines.py: {e} ({INSTALL})", file=sys.stderr)
    sys.exit(MISSING_MODULES)


def java_found():
    home = os.environ.get("JAVA_HOME")
    if home and Path(home, "bin", "java").exists():
        return True
    return shutil.which("java") is not None


# --- the workspace's tables ----------------------------------------------------------------


def workspace_tables(root):
    """Table name → its folders, one per committed output that lists it (outputs by name, as
    grasp_io::Workspace::committed_tables orders them)."""
    tables = {}
    stages = root / "stages"
    if not stages.is_dir():
        return tables
    for output in sorted(p for p in stages.iterdir() if p.is_dir()):
        manifest = output / "MANIFEST.json"
        if not manifest.is_file():
            continue
        m = json.loads(manifest.read_text())
        for table in sorted(m["tables"]):
            tables.setdefault(table, []).append(output / m["version"] / table)
    return tables


def part_globs(dirs):
    """The `part-*.parquet` pattern of each folder that has parts, and the number of parts."""
    globs, parts = [], 0
    for d in dirs:
        n = len(glob.glob(str(d / "part-*.parquet")))
        if n:
            globs.append(str(d / "part-*.parquet"))
            parts += n
    return globs, parts


def tables_read(sql, tables):
    """The workspace tables the query names (as whole words)."""
    return [t for t in tables if re.search(rf"\b{re.escape(t)}\b", sql)]


# --- dialects --------------------------------------------------------------------------------

VALUES_RE = re.compile(r"FROM\s*\(\s*VALUES\s*((?:\([^()]*\)\s*,?\s*)+)\)", re.IGNORECASE)


def name_values_columns(sql):
    def alias(m):
        first = re.match(r"\(([^()]*)\)", m.group(1)).group(1)
        cols = ", ".join(f"column{k + 1}" for k in range(len(first.split(","))))
        return f"FROM (VALUES {m.group(1).strip()}) AS v({cols})"

    return VALUES_RE.subn(alias, sql)


def rename_function(old, new):
    pattern = re.compile(rf"\b{old}\s*\(", re.IGNORECASE)
    return lambda sql: pattern.subn(f"{new}(", sql)


SUBSTITUTIONS = {
    "spark": [
        ("VALUES columns named column1, column2", name_values_columns),
        ("make_array( -> array(", rename_function("make_array", "array")),
        ("array_element( -> element_at(", rename_function("array_element", "element_at")),
    ],
    "duckdb": [
        ("VALUES columns named column1, column2", name_values_columns),
        ("make_array( -> list_value(", rename_function("make_array", "list_value")),
        ("array_element( -> list_extract(", rename_function("array_element", "list_extract")),
    ],
}


def dialect(sql, engine):
    """The query for `engine`, and what was substituted how many times. A substitution whose
    construct the query uses must happen: the constructs are detected on the original text."""
    done = {}
    for name, substitute in SUBSTITUTIONS[engine]:
        sql, n = substitute(sql)
        done[name] = n
    return sql, done


# --- running ---------------------------------------------------------------------------------


def run_spark(sql, tables, scratch):
    # Bind the driver to the loopback address (no warning about the host name, no network).
    os.environ.setdefault("SPARK_LOCAL_IP", "127.0.0.1")
    spark = (
        SparkSession.builder.master("local[2]")
        .appName("grasp-interop")
        .config("spark.ui.enabled", "false")
        .config("spark.ui.showConsoleProgress", "false")
        .config("spark.sql.session.timeZone", "UTC")
        .config("spark.sql.shuffle.partitions", "2")
        .config("spark.driver.host", "127.0.0.1")
        .config("spark.driver.bindAddress", "127.0.0.1")
        .config("spark.sql.warehouse.dir", str(Path(scratch, "spark-warehouse")))
        .config("spark.driver.extraJavaOptions", f"-Djava.io.tmpdir={scratch}")
        .getOrCreate()
    )
    try:
        spark.sparkContext.setLogLevel("ERROR")
        started = time.monotonic()
        for name, globs in tables.items():
            spark.read.parquet(*globs).createOrReplaceTempView(name)
        df = spark.sql(sql)
        rows = [tuple(r) for r in df.collect()]
        info = {
            "version": spark.version,
            "master": spark.sparkContext.master,
            "ansi": spark.conf.get("spark.sql.ansi.enabled"),
            "columns": df.columns,
            "types": {f.name: f.dataType.simpleString() for f in df.schema.fields},
            "query_s": round(time.monotonic() - started, 3),
        }
        return info, rows
    finally:
        spark.stop()


def run_duckdb(sql, tables, _scratch):
    con = duckdb.connect()
    try:
        started = time.monotonic()
        for name, globs in tables.items():
            con.execute(
                f"CREATE VIEW {name} AS SELECT * FROM read_parquet({json.dumps(globs)})"
            )
        result = con.sql(sql)
        columns, types = result.columns, [str(t) for t in result.types]
        rows = result.fetchall()
        info = {
            "version": duckdb.__version__,
            "columns": columns,
            "types": dict(zip(columns, types)),
            "query_s": round(time.monotonic() - started, 3),
        }
        return info, rows
    finally:
        con.close()


RUNNERS = {"spark": run_spark, "duckdb": run_duckdb}


# --- grasp's output --------------------------------------------------------------------------


def read_grasp_output(path):
    """(format, columns, rows) of `grasp sql` CSV or JSON-lines output. CSV cells stay text
    (an empty cell is NULL) and rows are tuples in the header's order. JSON values are typed
    and rows are dicts: a line leaves its NULLs out, so JSON carries neither the column order
    nor an all-NULL column, and `columns` is the union of the keys (the CSV checks order)."""
    text = Path(path).read_text()
    if text.lstrip().startswith("{"):
        objects = [json.loads(line) for line in text.splitlines() if line.strip()]
        columns = []
        for o in objects:
            columns += [k for k in o if k not in columns]
        return "json", columns, objects
    reader = csv.reader(text.splitlines())
    columns = next(reader, [])
    rows = [tuple(None if v == "" else v for v in r) for r in reader]
    return "csv", columns, rows


# --- comparing -------------------------------------------------------------------------------


def compare_cell(want, got, tally):
    """`want` from grasp (typed from JSON, or text from CSV), `got` from an engine. Returns
    None when they agree, else why not; counts float cells in `tally`."""
    if want is None or got is None:
        return None if want is None and got is None else "NULL on one side"
    if isinstance(got, str):
        return None if str(want) == got else "strings differ"
    if isinstance(got, bool):
        ok = (want is got) if isinstance(want, bool) else str(want).lower() == str(got).lower()
        return None if ok else "booleans differ"
    if isinstance(got, int) and not isinstance(want, float):
        try:
            return None if int(want) == got else "integers differ"
        except ValueError:
            return "not an integer"
    # A float (an engine's DOUBLE or DECIMAL; grasp's float, or an integer-valued one).
    try:
        w, g = float(want), float(got)
    except (TypeError, ValueError):
        return "not a number"
    if w == g or (math.isnan(w) and math.isnan(g)):
        tally["exact"] += 1
        return None
    rel = abs(w - g) / max(abs(w), abs(g))
    tally["max_rel_diff"] = max(tally["max_rel_diff"], rel)
    if rel <= REL_TOL:
        tally["within_tolerance"] += 1
        return None
    return f"floats differ (relative {rel:.3g})"


def compare(grasp_columns, grasp_rows, columns, rows):
    if grasp_rows and isinstance(grasp_rows[0], dict):  # JSON: keys, in the engine's order
        agree = set(grasp_columns) <= set(columns)
        grasp_rows = [tuple(o.get(c) for c in columns) for o in grasp_rows]
    else:
        agree = list(columns) == list(grasp_columns)
    out = {"rows": len(rows), "columns_agree": agree}
    tally = {"exact": 0, "within_tolerance": 0, "max_rel_diff": 0.0}
    mismatches, n_bad = [], 0

    def mismatch(m):
        nonlocal n_bad
        n_bad += 1
        if len(mismatches) < 10:
            mismatches.append(m)

    if not out["columns_agree"]:
        mismatch({"columns": {"grasp": grasp_columns, "engine": list(columns)}})
    if len(rows) != len(grasp_rows):
        mismatch({"rows": {"grasp": len(grasp_rows), "engine": len(rows)}})
    if out["columns_agree"]:
        for i, (w, g) in enumerate(zip(grasp_rows, rows)):
            for c, a, b in zip(columns, w, g):
                why = compare_cell(a, b, tally)
                if why:
                    mismatch({"row": i, "column": c, "grasp": a, "engine": jsonable(b), "why": why})
    out["float_cells"] = tally
    out["agree"] = n_bad == 0
    out["mismatches"] = n_bad
    out["first_mismatches"] = mismatches
    return out


def jsonable(v):
    if isinstance(v, decimal.Decimal):
        return str(v)
    return v


def main(argv):
    repo = Path(__file__).resolve().parents[2]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("workspace", type=Path)
    ap.add_argument("grasp_output", nargs="+", type=Path)
    ap.add_argument("--query", type=Path, default=repo / "sql" / "heatmap.sql")
    ap.add_argument("--engines", default=",".join(ENGINES))
    args = ap.parse_args(argv[1:])
    engines = [e for e in args.engines.split(",") if e]
    if any(e not in ENGINES for e in engines):
        ap.error(f"--engines: choose from {','.join(ENGINES)}")
    if "spark" in engines and not java_found():
        print(f"engines.py: no `java` on PATH and no $JAVA_HOME ({INSTALL})", file=sys.stderr)
        return MISSING_MODULES

    original = args.query.read_text()
    all_tables = workspace_tables(args.workspace)
    tables, table_info = {}, {}
    for name in tables_read(original, all_tables):
        globs, parts = part_globs(all_tables[name])
        if globs:
            tables[name] = globs
        table_info[name] = {
            "outputs": [d.parent.parent.name for d in all_tables[name]],
            "parts": parts,
        }
    if not tables:
        print(f"engines.py: {args.workspace} has none of the tables the query reads", file=sys.stderr)
        return 2

    grasp = {}
    for path in args.grasp_output:
        fmt, columns, rows = read_grasp_output(path)
        grasp[str(path)] = {"format": fmt, "columns": columns, "rows": rows}

    summary = {
        "query": str(args.query),
        "workspace": str(args.workspace),
        "tables": table_info,
        "tolerance": {"relative": REL_TOL},
        "grasp": {p: {"format": g["format"], "rows": len(g["rows"]), "columns": g["columns"]}
                  for p, g in grasp.items()},
        "engines": {},
    }
    agree = True
    with tempfile.TemporaryDirectory(prefix="grasp-engines-") as scratch:
        for engine in engines:
            sql, substituted = dialect(original, engine)
            started = time.monotonic()
            info, rows = RUNNERS[engine](sql, tables, scratch)
            info["seconds"] = round(time.monotonic() - started, 3)
            info["substitutions"] = substituted
            info["against"] = {}
            for path, g in grasp.items():
                result = compare(g["columns"], g["rows"], info["columns"], rows)
                info["against"][path] = result
                agree &= result["agree"]
            summary["engines"][engine] = info
    summary["agree"] = agree
    json.dump(summary, sys.stdout, indent=1, default=jsonable)
    print()
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
