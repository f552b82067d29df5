import sys

try:
    from .cli import entry
except KeyboardInterrupt:  # Ctrl-C while the command line's modules load: one line, no traceback
    sys.stderr.write("ccik: interrupted\n")
    sys.exit(130)

entry()
