"""Subcommands of ``servoforge``: one module each, discovered by :mod:`servoforge.cli`.

A module defines ``register(subparsers)`` (and optionally ``GROUP``); see the CLI module.
Shared argument helpers live in :mod:`servoforge.commands._common`.
"""
