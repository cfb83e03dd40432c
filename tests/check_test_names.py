#!/usr/bin/env python3
"""Every Catch test case must be one ctest entry that runs it.

catch_discover_tests registers each test case by name, and CMake splits a name at ';' (a list
separator): the halves match no test case, Catch runs nothing, and ctest counts them as passed.
Five test cases went unrun that way until 2026-12-17. Usage: check_test_names.py TEST_BINARY..."""
import subprocess, sys

bad = []
for binary in sys.argv[1:]:
    out = subprocess.run([binary, "--list-test-names-only"], capture_output=True, text=True).stdout  # the exit code is the count
    names = [l for l in out.splitlines() if l.strip()]
    if not names:
        bad.append(f"{binary}: lists no test cases")
    bad += [f"{binary}: {n!r} holds ';' (ctest would split it and run nothing)" for n in names if ";" in n]
    print(f"{binary}: {len(names)} test cases")
if bad:
    print("\n".join(bad), file=sys.stderr)
    sys.exit(1)
