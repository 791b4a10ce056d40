#!/usr/bin/env python3
"""Checks a momac run's merged HDR interval log against its latency report.

Usage: check_hlog.py SESSION/latency.hlog SESSION/report.json
       check_hlog.py SESSION/hlog SESSION/report.json   (every *.hlog in the folder: the
                                                        processes' own logs, merged here)

Reads every interval of the log with Python's `hdrh` (PyPI `hdrhistogram`;
`hdrh.log.HistogramLogReader`, reference histogram 1 ns..60 s, 3 significant digits, as the
momac harness records), adds the intervals per tag (`get_tag()`), and compares each tag's
count and p99 with the row of the same tag in report.json (launch's own report, from the same
log): both within 1 %.

Which sample is "the p99": the reference HdrHistogram (Java, and the Rust crate launch uses)
takes the ceil(0.99 N)-th smallest; `hdrh`'s `get_value_at_percentile` rounds to the nearest
rank instead (int(0.99 N + 0.5)). The two agree for large N and differ by one sample for small
ones (53 samples: the 53rd against the 52nd), which in a sparse tail can be far more than 1 %.
So the p99 compared is the reference rank rule applied to hdrh's decoded histogram (its own
recorded-value iterator); hdrh's `get_value_at_percentile(99)` is printed beside it. Every tag of either side must be on
the other (a report row with no samples needs no log line). Prints one line per tag; exits 0
if all match, 1 on any mismatch, 2 on bad input.
"""

import json
import math
import sys

TOLERANCE = 0.01
GROUPS = ("stages", "end_to_end", "loop_periods", "other")


def load_log(path):
    """Tag -> [merged histogram, intervals] from the interval log at `path`, or from every
    `*.hlog` in it if `path` is a folder."""
    import os

    if os.path.isdir(path):
        per_tag = {}
        for name in sorted(os.listdir(path)):
            if name.endswith(".hlog"):
                for tag, (hist, n) in load_log(os.path.join(path, name)).items():
                    if tag in per_tag:
                        per_tag[tag][0].add(hist)
                        per_tag[tag][1] += n
                    else:
                        per_tag[tag] = [hist, n]
        return per_tag

    from hdrh.histogram import HdrHistogram
    from hdrh.log import HistogramLogReader

    reader = HistogramLogReader(path, HdrHistogram(1, 60_000_000_000, 3))
    per_tag = {}
    while True:
        interval = reader.get_next_interval_histogram()
        if interval is None:
            break
        tag = interval.get_tag() or "untagged"
        if tag not in per_tag:
            per_tag[tag] = [HdrHistogram(1, 60_000_000_000, 3), 0]
        per_tag[tag][0].add(interval)
        per_tag[tag][1] += 1
    return per_tag


def load_report(path):
    """Tag -> (count, p99_ns or None) from report.json at `path`."""
    with open(path, encoding="utf-8") as f:
        report = json.load(f)
    rows = {}
    for group in GROUPS:
        for row in report.get(group, []):
            rows[row["tag"]] = (row["count"], row["p99_ns"])
    return rows


def p99_reference(hist):
    """The reference rank rule: the highest equivalent value of the bucket holding the
    ceil(0.99 N)-th smallest sample (at least the first)."""
    target = max(1, math.ceil(0.99 * hist.get_total_count()))
    for item in hist.get_recorded_iterator():
        if item.total_count_to_this_value >= target:
            return item.value_iterated_to
    return hist.get_max_value()


def within(a, b):
    return abs(a - b) <= TOLERANCE * max(abs(a), abs(b))


def main(argv):
    if len(argv) != 3:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    try:
        import hdrh  # noqa: F401
    except ImportError:
        print("check_hlog: Python module hdrh missing: pip install hdrhistogram", file=sys.stderr)
        return 2
    log = load_log(argv[1])
    rows = load_report(argv[2])
    failures = 0
    print(f"{'tag':<24} {'intervals':>9} {'count hdrh':>11} {'count report':>12} "
          f"{'p99 hdrh ms':>12} {'(nearest rank)':>14} {'p99 report ms':>13}  result")
    for tag in sorted(set(log) | set(rows)):
        hist, intervals = log.get(tag, (None, 0))
        count, p99 = rows.get(tag, (None, None))
        h_count = hist.get_total_count() if hist is not None else 0
        h_p99 = p99_reference(hist) if h_count else None
        h_p99_nearest = hist.get_value_at_percentile(99) if h_count else None
        if tag not in rows:
            verdict = "FAIL: in the log, not in the report"
        elif h_count == 0 and count == 0:
            verdict = "ok (no samples)"
        elif hist is None:
            verdict = "FAIL: in the report, not in the log"
        elif not within(h_count, count):
            verdict = "FAIL: count differs"
        elif p99 is None or not within(h_p99, p99):
            verdict = "FAIL: p99 differs by more than 1 %"
        else:
            verdict = "ok"
        failures += not verdict.startswith("ok")
        ms = lambda v: "-" if v is None else f"{v / 1e6:.3f}"
        print(f"{tag:<24} {intervals:>9} {h_count:>11} {'-' if count is None else count:>12} "
              f"{ms(h_p99):>12} {ms(h_p99_nearest):>14} {ms(p99):>13}  {verdict}")
    if not log and not rows:
        print("check_hlog: no tags in the log nor the report", file=sys.stderr)
    print(f"check_hlog: {len(set(log) | set(rows))} tag(s), {failures} mismatch(es)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
