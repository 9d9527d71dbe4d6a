"""``python -m canon COMMAND``: the project's jobs (``quickstart``; ``train`` and ``evaluate``
are also ``python -m canon.train`` / ``python -m canon.evaluate``; ``curves`` plots runs'
validation curves, ``compare`` puts evaluation reports side by side, ``pairs`` shows a
report's per-pair errors as a matrix, ``match`` matches
shapes from files, ``models`` lists the shipped models, ``tables`` regenerates the results tables from the
reports)."""
import sys
from importlib import import_module


def main(argv=None) -> int:
    """Dispatch ``python -m canon COMMAND [...]``: each command's module is imported by name
    when it runs, so that one command loads only what it uses."""
    argv = sys.argv[1:] if argv is None else list(argv)
    commands = {"quickstart": "canon.cli.quickstart", "train": "canon.train",
                "evaluate": "canon.evaluate", "curves": "canon.evaluation.curves",
                "compare": "canon.evaluation.compare", "pairs": "canon.evaluation.pair_matrix",
                "match": "canon.cli.match", "models": "canon.cli.models",
                "tables": "canon.evaluation.tables"}
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in commands:
        print("usage: python -m canon {quickstart,train,evaluate,curves,compare,pairs,match,models,tables} [--help]\n\n"
              "  quickstart  prepare synthetic humans, train the CPU preset, evaluate, report\n"
              "  train       train a model on a prepared dataset (python -m canon.train)\n"
              "  evaluate    score a checkpoint on a prepared dataset (python -m canon.evaluate)\n"
              "  curves      plot and compare the validation curves of training runs\n"
              "  compare     PCK curves and numbers of several evaluation reports together\n"
              "  pairs       a report's per-pair errors as a source x target matrix\n"
              "  match       match two shapes (or lists of pairs): map, picture, HTML view\n"
              "  models      the shipped models and their cards (--build regenerates them)\n"
              "  tables      regenerate the results tables of the README and docs from the reports")
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    return import_module(commands[argv[0]]).main(argv[1:]) or 0


if __name__ == "__main__":
    sys.exit(main())
