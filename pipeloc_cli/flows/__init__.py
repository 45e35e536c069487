"""The pipelines, above the libraries: simulate, localize, score, plot, sweep, demo.

Each flow reads the user's files, drives the libraries (``sim``, ``filters``,
``scoring``, ``plots``, ``logs``, ``network``) and writes outputs
atomically; the commands in :mod:`pipeloc_cli.cli` only parse options, call
one flow and render its result. Nothing here prints: progress is a callback.
"""
