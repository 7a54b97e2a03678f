"""Compile count and seconds per test file, from a suite run with NETAIF_COMPILE_LOG set.

    NETAIF_COMPILE_LOG=/tmp/compiles.tsv pytest -q tests --junitxml=/tmp/suite.xml
    python scripts/benchmarks/suite_compiles.py /tmp/compiles.tsv [--junit /tmp/suite.xml] [--top 20]

Prints, per test file, its XLA compiles (count, seconds) beside its wall seconds from the JUnit
file, and the costliest single compiles: where sharing a program, or a smaller one, pays.
"""

from __future__ import annotations

import argparse
import collections
import xml.etree.ElementTree as ET


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", help="the NETAIF_COMPILE_LOG file (test id <TAB> seconds per line)")
    parser.add_argument("--junit", help="pytest --junitxml file, for each file's wall seconds")
    parser.add_argument("--top", type=int, default=20, help="how many single compiles to list (default 20)")
    args = parser.parse_args()
    per_file = collections.defaultdict(list)
    per_test = collections.defaultdict(float)
    per_program = collections.defaultdict(list)     # (file, function name) -> compile seconds
    for line in open(args.log):
        fields = line.rstrip("\n").split("\t")
        test, seconds = fields[0], float(fields[-1])
        name = fields[1] if len(fields) == 3 else "?"   # logs before the name was recorded
        per_file[test.split("::")[0].split("/")[-1]].append(seconds)
        per_test[test] += seconds
        per_program[test.split("::")[0].split("/")[-1], name].append(seconds)
    wall = collections.Counter()
    if args.junit:
        for case in ET.parse(args.junit).iter("testcase"):
            wall[case.get("classname").split(".")[-1] + ".py"] += float(case.get("time"))
    print(f"| file | compiles | compile s | wall s |\n| --- | ---: | ---: | ---: |")
    files = sorted(set(per_file) | set(wall), key=lambda f: -sum(per_file.get(f, [0])))
    for f in files:
        c = per_file.get(f, [])
        print(f"| {f} | {len(c)} | {sum(c):.1f} | {wall.get(f, 0):.1f} |")
    total = sum(sum(c) for c in per_file.values())
    print(f"| **all** | {sum(len(c) for c in per_file.values())} | {total:.1f} | {sum(wall.values()):.1f} |\n")
    print("Costliest tests by compile seconds:")
    for test, seconds in sorted(per_test.items(), key=lambda kv: -kv[1])[: args.top]:
        print(f"  {seconds:7.1f} s  {test}")
    print("\nCostliest programs by name and file (compiles, seconds): a name compiled in several files,"
          "\nor many times in one, is where one shared program would pay:")
    for (f, name), seconds in sorted(per_program.items(), key=lambda kv: -sum(kv[1]))[: args.top]:
        print(f"  {sum(seconds):7.1f} s  {len(seconds):4d} x  {name}  ({f})")


if __name__ == "__main__":
    main()
