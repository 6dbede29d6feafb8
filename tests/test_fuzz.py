"""A short budget of the command-line fuzzer (tests/fuzz.py; `make fuzz` runs 10,000 cases):
a fixed seed, a few hundred cases, zero tracebacks, exit codes 0-4, valid JSON."""

from __future__ import annotations

from fuzz import run_fuzz


def test_the_fuzzer_finds_no_traceback() -> None:
    summary = run_fuzz(200, seed=0)
    assert summary.cases == 200
    assert len(summary.by_command) == 8, summary.by_command  # every subcommand was drawn
    assert summary.failures == 0, summary.report()
    assert summary.exit_codes[0] > 0 and summary.exit_codes[2] > 0, summary.report()
