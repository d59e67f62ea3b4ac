"""Checks a venv against pins: `python scripts/venv-pins.py TAG MODULE NAME==VERSION...`.
Exits 1 (printing what differs) unless every package has exactly its pinned version and MODULE
imports; used by scripts/devkit-venv.sh, scripts/train-venv.sh and scripts/bench-venv.sh."""
import importlib
import sys
from importlib.metadata import PackageNotFoundError, version

tag, module, pins = sys.argv[1], sys.argv[2], sys.argv[3:]
bad = []
for pin in pins:
    name, want = pin.split("==")
    try:
        have = version(name)
    except PackageNotFoundError:
        have = None
    if have != want:
        bad.append(f"{name}: have {have}, want {want}")
if bad:
    print(f"{tag}: " + "; ".join(bad))
    sys.exit(1)
importlib.import_module(module)
