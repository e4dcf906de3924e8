"""Run the whole fuzz corpus and print issue #19's table (outcomes per group) and every failing case.

    OMP_NUM_THREADS=1 .venv/bin/python tests/cli/fuzz/measure.py [--timeout 60] [--group WORD] [--fast] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from corpus import GROUPS, cases  # noqa: E402
from runner import KINDS, judge, preload, run_case  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--group", help="only groups containing this word")
    ap.add_argument("--name", help="only cases whose name contains this")
    ap.add_argument("--fast", action="store_true", help="skip the cases marked slow (model loads, rendering)")
    ap.add_argument("--json", help="write every case's outcome here")
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args()
    preload()
    todo = [c for c in cases() if (a.group is None or a.group in c.group) and (a.name is None or a.name in c.name)
            and not (a.fast and c.slow)]
    root = Path(tempfile.mkdtemp(prefix="pgr2m-fuzz-"))
    table: dict[str, Counter] = {g: Counter() for g in GROUPS}
    failures, records = [], []
    for i, case in enumerate(todo):
        folder = root / f"c{i:04d}"
        res = run_case(case, folder, a.timeout)
        why = judge(case, res, folder)
        t = table[case.group]
        t["tried"] += 1
        t[res.kind] += 1
        t["allowed"] += why is None
        records.append({"group": case.group, "case": case.name, "expect": case.expect, "kind": res.kind, "rc": res.rc,
                        "ok": why is None, "why": why, "seconds": round(res.seconds, 2),
                        "stderr": res.stderr.strip()[-500:]})
        if why is not None:
            failures.append((case, why))
        if a.verbose or why is not None:
            print(f"[{i + 1}/{len(todo)}] {'ok ' if why is None else 'BAD'} {case.group} | {case.name} | {res.kind} "
                  f"{res.seconds:.1f}s" + ("" if why is None else f" | {why[:300]}"), flush=True)
        shutil.rmtree(folder, ignore_errors=True)
    shutil.rmtree(root, ignore_errors=True)
    cols = ["tried", "allowed"] + list(KINDS)
    print("\n| group | " + " | ".join(cols) + " |")
    print("| --- " * (len(cols) + 1) + "|")
    total = Counter()
    for g in GROUPS:
        if table[g]["tried"]:
            print(f"| {g} | " + " | ".join(str(table[g][c]) for c in cols) + " |")
            total.update(table[g])
    print("| all | " + " | ".join(str(total[c]) for c in cols) + " |")
    print(f"\n{len(failures)} of {len(todo)} cases not allowed")
    if a.json:
        Path(a.json).write_text(json.dumps(records, indent=1) + "\n")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
