"""The ``sotseq`` command line.

:mod:`~sotseq.cli.main` parses and dispatches; ``execute`` and ``robustness`` are in
:mod:`~sotseq.cli.execute`.
"""
