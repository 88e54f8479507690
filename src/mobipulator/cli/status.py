"""The command line's exit statuses (kept apart: ``mobipulator --help`` imports only this)."""

#: Success.
EXIT_OK = 0
#: The run found a problem: a constraint violation, a plan that missed its goal.
EXIT_PROBLEM = 1
#: Bad input: a malformed file, a flag out of range (one line on stderr).
EXIT_BAD_INPUT = 2
#: Interrupted (Ctrl-C), as a shell reports SIGINT.
EXIT_INTERRUPTED = 130
