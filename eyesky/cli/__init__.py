"""The command line: ``eyesky SUBCOMMAND`` (:mod:`~eyesky.cli.main`), one small module per
subcommand that parses its arguments and calls one library function.  Known errors
(:class:`~eyesky.errors.EyeskyError`) become one line on stderr and exit status 1; bad usage 2.
"""
