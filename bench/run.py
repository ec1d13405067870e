"""`make bench`: speed and memory benchmarks of crane_sc, printed as tables (ratios measured side by side)."""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import control_period  # noqa: E402
import feedforward  # noqa: E402
import graph  # noqa: E402

SECTIONS = {"feedforward": feedforward, "control_period": control_period, "graph": graph}


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--only", choices=sorted(SECTIONS), action="append", help="run only these sections")
    args = ap.parse_args()
    for name in args.only or SECTIONS:
        mod = SECTIONS[name]
        mod.print_table(mod.run())
        print()


if __name__ == "__main__":
    main()
