"""The command lines' help formatter: each default shown once, and only when it says something."""

from __future__ import annotations

import argparse

__all__ = ["HelpFormatter"]


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``ArgumentDefaultsHelpFormatter`` that adds ``(default: X)`` only when the help text does
    not name its default already, and not for None, False or empty defaults (flags, "unset")."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text.lower() or "%(default)" in text:
            return text
        dflt = action.default
        if dflt is None or dflt is False or dflt is argparse.SUPPRESS or \
                (isinstance(dflt, (str, list)) and len(dflt) == 0):
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            return text + " (default: %(default)s)"
        return text
