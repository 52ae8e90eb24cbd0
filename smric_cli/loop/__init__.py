"""The real-time loop: clock, absolute-deadline scheduler, RT settings, safety and the runner.

Modules: :mod:`~smric_cli.loop.stop` (why a run stopped, exit codes), :mod:`~smric_cli.loop.clock`
(the monotonic clock and a fake one for tests), :mod:`~smric_cli.loop.scheduler` (deadlines,
timing records, overrun policy), :mod:`~smric_cli.loop.rt` (SCHED_FIFO, mlockall, affinity, timer
slack, GC), :mod:`~smric_cli.loop.safety` (limits, envelope, watchdog, NaN guard) and
:mod:`~smric_cli.loop.runner` (read -> update -> write -> log, safe output on every stop).
"""
