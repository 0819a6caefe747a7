"""Pose decoders fuzzed: 100,000 seeded bad CDR messages through each decoder and validator.

Every case of ``bench/robustness/cdr_cases.py`` (random, truncated, byte-flipped and
oversized bytes, wrong encapsulations, absurd string lengths, special floats, non-unit
quaternions, and valid messages as the control) goes to each decoder of
``msg_adapters.POSE_DECODERS`` (PoseStamped bytes to the TransformStamped decoder too: the
wrong type is one more bad message) and to ``PoseValidator.from_cdr`` with it, as the node
takes a pose. It counts, by kind of case and decoder, what the validator accepted and what
it rejected by reason, and every exception that is not the decoder's ValueError (there must
be none: the bench exits 1 otherwise, naming the first case of each). The validator forgets
the last stamp before each case (``restart``), so that each case is judged on its own bytes
and none for the stamp of the one before; it expects frame ``tissue``. Time per case is
``from_cdr``'s (decoding and validation) on this machine.

    .venv/bin/python -m bench fuzz_poses                # writes docs/results/fuzz_poses.md
    .venv/bin/python -m bench fuzz_poses --cases 2000   # a quick look (no doc written)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import Counter, defaultdict

from bench.machine import commit, describe, write_doc
from bench.robustness.cdr_cases import FRAME_ID, KINDS, cases
from msg_adapters import POSE_DECODERS, PoseValidator
from msg_adapters.poses import (REJECT_BACKWARDS, REJECT_DUPLICATE, REJECT_FRAME,
                                REJECT_MALFORMED, REJECT_NON_FINITE, REJECT_QUATERNION)

CASES = 100_000
REASONS = (REJECT_MALFORMED, REJECT_NON_FINITE, REJECT_QUATERNION, REJECT_FRAME,
           REJECT_BACKWARDS, REJECT_DUPLICATE)


def run(n: int, seed: int) -> dict:
    """Every case through every decoder: outcome counts by (kind, decoder, bytes: ``own``
    type, ``other`` type or ``none``), the time of each call [s] by decoder, the first case
    of each unexpected exception."""
    validators = {name: PoseValidator(frame_id=FRAME_ID) for name in POSE_DECODERS}
    outcomes: dict[tuple[str, str, str], Counter] = defaultdict(Counter)
    times: dict[str, list[float]] = {name: [] for name in POSE_DECODERS}
    kind_times: dict[tuple[str, str, str], float] = defaultdict(float)
    first_failure: dict[str, str] = {}
    fed, raised = Counter(), Counter()
    clock = time.perf_counter
    for index, case in enumerate(cases(n, seed)):
        for name, decode in POSE_DECODERS.items():
            validator = validators[name]
            key = case.kind, name, _bytes_of(case.source, name)
            validator.restart()
            before = validator.accepted, sum(validator.rejected.values())
            rejected = Counter(validator.rejected)
            fed[name] += 1
            t0 = clock()
            try:
                sample = validator.from_cdr(case.data, decode)
            except Exception as exc:  # noqa: BLE001 - what the bench looks for
                elapsed = clock() - t0
                raised[name] += 1
                outcomes[key][f"exception {type(exc).__name__}"] += 1
                first_failure.setdefault(f"{name}: {type(exc).__name__}", (
                    f"case {index} (seed {seed}, kind {case.kind}, from {case.source}, "
                    f"{len(case.data)} bytes {case.data[:64].hex()}...): {exc}"))
            else:
                elapsed = clock() - t0
                if sample is not None:
                    outcomes[key]["accepted"] += 1
                else:
                    (reason,) = (validator.rejected - rejected).keys()
                    outcomes[key][reason] += 1
                counted = validator.accepted + sum(validator.rejected.values())
                if counted != before[0] + before[1] + 1:
                    outcomes[key]["not counted"] += 1
            times[name].append(elapsed)
            kind_times[key] += elapsed
    for name, validator in validators.items():  # the validator's own totals agree
        total = validator.accepted + sum(validator.rejected.values())
        if total != fed[name] - raised[name]:
            first_failure.setdefault(f"{name}: counts", f"{total} counted of "
                                     f"{fed[name] - raised[name]} that did not raise")
    return {"outcomes": outcomes, "times": times, "kind_times": kind_times,
            "failures": first_failure, "fed": fed}


def _bytes_of(source: str, decoder: str) -> str:
    return "none" if source == "none" else "own" if source == decoder else "other"


def _us(seconds: float) -> str:
    return f"{seconds * 1e6:.1f}"


def write(result: dict, n: int, seed: int, machine: str, elapsed_s: float) -> None:
    outcomes, times, kind_times = result["outcomes"], result["times"], result["kind_times"]
    exceptions = sum(v for c in outcomes.values() for o, v in c.items()
                     if o.startswith("exception") or o == "not counted")
    reasons = [r for r in REASONS if any(c[r] for c in outcomes.values())]
    lines = [
        "# Pose decoders fuzzed with bad CDR",
        "",
        f"Written by `.venv/bin/python -m bench fuzz_poses` (`--cases {n} --seed {seed}`); "
        f"cases from `bench/robustness/cdr_cases.py`, each through both decoders of "
        f"`POSE_DECODERS` and `PoseValidator.from_cdr` (frame `{FRAME_ID}`, last stamp "
        f"forgotten before each case). Code at commit {commit()}.",
        f"Machine: {machine}. The whole run took {elapsed_s:.1f} s.",
        "",
        f"**Exceptions other than the decoders' ValueError, and messages not counted: "
        f"{exceptions}.** Every message is accepted or counted rejected by reason "
        f"(`malformed`: the decoder's ValueError).",
        "",
        "`bytes`: the decoder's own type, the `other` type (the wrong type is one more bad "
        "message), or `none` (random bytes).",
        "",
        "| kind | decoder | bytes | cases | accepted | " + " | ".join(reasons) +
        " | exceptions | mean [us] |",
        "|---|---|---|---:|---:|" + "---:|" * len(reasons) + "---:|---:|",
    ]
    for kind in KINDS:
        for name in POSE_DECODERS:
            for relation in ("own", "other", "none"):
                c = outcomes.get((kind, name, relation), Counter())
                total = sum(c.values())
                if not total:
                    continue
                errors = sum(v for o, v in c.items() if o.startswith("exception") or
                             o == "not counted")
                lines.append(
                    f"| {kind} | {name} | {relation} | {total:,} | {c['accepted']:,} | " +
                    " | ".join(f"{c[r]:,}" for r in reasons) +
                    f" | {errors} | {_us(kind_times[kind, name, relation] / total)} |")
    lines += ["", "Time per case of `from_cdr` (decoding and validation), all kinds:", "",
              "| decoder | cases | median [us] | p99 [us] | max [us] |",
              "|---|---:|---:|---:|---:|"]
    for name, t in times.items():
        t = sorted(t)
        lines.append(f"| {name} | {len(t):,} | {_us(statistics.median(t))} | "
                     f"{_us(t[int(0.99 * (len(t) - 1))])} | {_us(t[-1])} |")
    lines += ["", "Kinds (see the module's docstring): `random` bytes of 0 to 4096; "
              "`truncated` valid messages cut at any offset; `flipped` 1 to 8 bytes xor-ed; "
              "`oversized` up to 64 KiB after a valid message; `encapsulation` unknown or "
              "wrong-order headers, option bytes (still valid), valid big-endian messages; "
              "`string_length` frame_id / child_frame_id lengths of 0, past the end, random "
              "or up to 2**32 - 1; `floats` NaN, infinities, denormals, huge values; "
              "`quaternion` zero, scaled or arbitrary; `valid` the control (a tenth in "
              "another frame). Bytes of the `other` type are `malformed` almost always: CDR "
              "carries no type, so a message that happens to have the other's layout "
              "decodes (a truncated TransformStamped as a PoseStamped, its child_frame_id "
              "read as doubles). Accepted cases of a bad kind are ones its breakage left "
              "valid: option bytes, a flip in a double's low bits, a string length that "
              "keeps the alignment and the frame (the terminating NUL is not checked), "
              "denormals, -0.0 or huge finite values (any finite position is accepted)."]
    if result["failures"]:
        lines += ["", "First case of each failure:", ""]
        lines += [f"- {k}: {v}" for k, v in result["failures"].items()]
    write_doc("fuzz_poses.md", lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=CASES, help=f"(default {CASES:,})")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    start = time.perf_counter()
    result = run(args.cases, args.seed)
    elapsed = time.perf_counter() - start
    for (kind, name, relation), c in sorted(result["outcomes"].items()):
        print(f"{kind:14s} {name:17s} {relation:5s} " +
              ", ".join(f"{o} {v}" for o, v in sorted(c.items())))
    for what, example in result["failures"].items():
        print(f"FAILURE {what}: {example}", file=sys.stderr)
    print(f"{args.cases:,} cases in {elapsed:.1f} s")
    if args.cases == CASES:
        write(result, args.cases, args.seed, describe(), elapsed)
    return 1 if result["failures"] or any(
        o.startswith("exception") or o == "not counted"
        for c in result["outcomes"].values() for o in c) else 0


if __name__ == "__main__":
    sys.exit(main())
