"""Bad-input attacks on every surface, each case classified (issue: hardening).

A surface is one ``cases_<surface>.py`` module exposing ``cases(tmp: Path) -> list[Case]``.
:func:`run_case` classifies one case as ``ok`` (exit 0, correct result), ``clean`` (non-zero
exit, one line that is not a traceback), ``traceback``, ``hang`` (over its time bound) or
``silent_wrong`` (exit 0 but the result check fails, or an error where a result was due).
"""
