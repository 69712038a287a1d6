import signal
import sys

# Ctrl-C while the modules load (a second or two) has nothing to keep: it ends the process at once, with no
# traceback; main() then handles it as flightval.interrupt says
signal.signal(signal.SIGINT, signal.SIG_DFL)

from flightval.cli import main  # noqa: E402

signal.signal(signal.SIGINT, signal.default_int_handler)
sys.exit(main())
