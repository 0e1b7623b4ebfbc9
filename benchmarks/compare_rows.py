"""Compare two evaluation runs row by row: ``python -m benchmarks.compare_rows A.csv B.csv``
(every column but the wall time; rows in the runner's order)."""
import sys

import pandas as pd


def main(argv=None) -> int:
    a_path, b_path = (argv or sys.argv[1:])[:2]
    a, b = pd.read_csv(a_path), pd.read_csv(b_path)
    same = [c for c in a.columns if c != "wall_time_s"]
    diff = [c for c in same if c not in b or not a[c].equals(b[c])] if len(a) == len(b) else same
    print(f"{len(a)} / {len(b)} rows; columns compared: {len(same)} (all but wall_time_s); "
          f"differing: {', '.join(diff) if diff else 'none'}")
    return 1 if diff else 0


if __name__ == "__main__":
    raise SystemExit(main())
