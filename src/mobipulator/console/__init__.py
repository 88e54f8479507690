"""The browser console: a local web application to see the desk, put the goal where you want
it, plan, run the task live (in simulation or on the robot) and stop it at any time.

Modules: :mod:`.session` (:class:`~mobipulator.console.session.Console`, the coordinator: its
status machine over the parts below, one lock, at most one worker), :mod:`.status` (what the
console is doing, and its refusal of a command now), :mod:`.clients` (who watches and who
drives), :mod:`.planning` (the page's plan, made in a worker and drawn), :mod:`.runs` (a task
run in its world, simulated or on the robot, how it ends and what it leaves), :mod:`.live_view`
(what the pages see live, and their sockets' wake-ups), :mod:`.document` (the scenario table,
its edits, validity and TOML), :mod:`.live` (the simulated world paced, stoppable and
watched), :mod:`.robot` (the robot as the console's world, with a Stop that acts at once),
:mod:`.camera_view` (the camera's latest frame, throttled and rectified onto the desk),
:mod:`.app` (the Starlette app: the page, the JSON API, the WebSocket) and :mod:`.server`
(uvicorn: bind, print the URL, serve). The page is ``static/`` (plain JavaScript and SVG). The
web stack is the ``console`` extra (``pip install 'mobipulator[console]'``); docs/console.md
documents the API.
"""

#: Requests a second one client may send (the default of ``--rate-limit``), and the burst it
#: may send at once, in seconds' worth of that rate (here, not in :mod:`.app`, so that the
#: command line reads them without the web stack).
RATE_PER_S = 60.0
BURST_SECONDS = 2.0
#: The ``--rate-limit`` values accepted [requests/s].
RATE_LIMIT_RANGE = (1.0, 10_000.0)
