"""The operator console: the paper's GUI (upload the swing, move to the initial configuration, start the
swing, watch desired against actual joints) in the browser, on Drake's Meshcat.

* :mod:`~brach_drake.console.logic`: the console's state machine (which buttons are enabled, what each does,
  the session log), plain Python, tested without a browser or a robot;
* :mod:`~brach_drake.console.driver`: the robot behind it, non-blocking: the MCU on a serial port, or the
  host-built firmware in lockstep with the Drake plant (software in the loop);
* :mod:`~brach_drake.console.web`: the console's own page and server (every control, the status and the
  plots; Host, Origin and a per-session token checked on every request), and the Meshcat view behind it;
* :mod:`~brach_drake.console.view`: Meshcat in a process of its own, the view only (no control acts on the
  robot through it).
"""
