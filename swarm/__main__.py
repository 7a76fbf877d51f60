"""`python -m swarm COMMAND ARGS` is `swarm COMMAND ARGS`: how the supervisor starts each child
(world, agent, router, observe), so every process's options are defined once, in swarm/cli/.

SIGINT is the supervisor's clean stop. A shell starts background jobs (`swarm up ... &` in a
script) with SIGINT ignored, every descendant inherits that, and Python then installs no
KeyboardInterrupt handler: a child would only die at the SIGTERM that follows, without closing.
So every process started this way takes SIGINT as KeyboardInterrupt."""

import signal

from swarm.cli import main

signal.signal(signal.SIGINT, signal.default_int_handler)
main()
