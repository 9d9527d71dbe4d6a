"""Run a command-line entry point with a SIGKILL planted in it, for ``tests/test_faults.py``.

    python tests/fault_run.py SPEC MODULE [ARGS...]

runs ``MODULE.main(ARGS)`` after wrapping the functions SPEC (JSON) names:

- ``"kill": {"target": "pkg.mod:attr", "call": K, "when": "before" | "after",
  "match": TEXT or null}``: the K-th call of ``pkg.mod.attr`` whose arguments' text contains
  TEXT kills this process with SIGKILL just before (or just after) the call runs, as
  ``kill -9`` or the out-of-memory killer would: no ``finally``, no ``atexit``, no flush;
- ``"count": [{"target": ..., "match": ...}, ...]`` and ``"counts_file": PATH``: how often
  each of those ran (calls matching TEXT), written to PATH as JSON ``{"target|match": n}``
  when ``main`` returns.

A target is looked up as a module attribute at call time (``os:replace`` catches every
atomic rename), so it must be called through its module, not through a name bound by
``from ... import`` before the wrap.
"""
import importlib
import json
import os
import signal
import sys


def _label(spec: dict) -> str:
    return f"{spec['target']}|{spec.get('match') or ''}"


def _matches(spec: dict, args, kwargs) -> bool:
    text = spec.get("match")
    return not text or any(text in str(a) for a in (*args, *kwargs.values()))


def _wrap(target: str, hooks: list) -> None:
    """Replace ``target`` by a wrapper calling each ``hook(when, args, kwargs)`` around it."""
    module_name, attr = target.split(":")
    module = importlib.import_module(module_name)
    real = getattr(module, attr)

    def wrapper(*args, **kwargs):
        for hook in hooks:
            hook("before", args, kwargs)
        out = real(*args, **kwargs)
        for hook in hooks:
            hook("after", args, kwargs)
        return out

    setattr(module, attr, wrapper)


def _kill_hook(spec: dict):
    seen = {"n": 0}

    def hook(when, args, kwargs):
        if when == "before" and _matches(spec, args, kwargs):
            seen["n"] += 1
        if seen["n"] == spec["call"] and when == spec.get("when", "before") \
                and _matches(spec, args, kwargs):
            os.kill(os.getpid(), signal.SIGKILL)
    return hook


def _count_hook(spec: dict, counts: dict):
    label = _label(spec)
    counts[label] = 0

    def hook(when, args, kwargs):
        if when == "before" and _matches(spec, args, kwargs):
            counts[label] += 1
    return hook


def main(argv) -> int:
    spec, module, args = json.loads(argv[0]), argv[1], argv[2:]
    hooks, counts = {}, {}
    if spec.get("kill"):
        hooks.setdefault(spec["kill"]["target"], []).append(_kill_hook(spec["kill"]))
    for c in spec.get("count", []):
        hooks.setdefault(c["target"], []).append(_count_hook(c, counts))
    for target, fns in hooks.items():
        _wrap(target, fns)
    try:
        rc = importlib.import_module(module).main(args)
    except SystemExit as e:
        rc = e.code
    finally:
        if spec.get("counts_file"):
            with open(spec["counts_file"], "w") as f:
                json.dump(counts, f)
    if isinstance(rc, str):
        print(rc, file=sys.stderr)
        return 1
    return rc or 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
