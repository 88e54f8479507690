"""The browser console: a local web application to see the desk, put the goal where you want
it, plan, run the task live (in simulation or on the robot) and stop it at any time.

Modules: :mod:`.session` (:class:`~mobipulator.console.session.Console`, the one state: the
scenario edited, its plan, the run, who drives, the live view), :mod:`.document` (the scenario
table, its edits, validity and TOML), :mod:`.live` (the simulated world paced, stoppable and
watched), :mod:`.robot` (the robot as the console's world, with a Stop that acts at once),
:mod:`.camera_view` (the camera's latest frame, throttled and rectified onto the desk),
:mod:`.app` (the Starlette app: the page, the JSON API, the WebSocket) and :mod:`.server`
(uvicorn: bind, print the URL, serve). The page is ``static/`` (plain JavaScript and SVG). The
web stack is the ``console`` extra (``pip install 'mobipulator[console]'``); docs/console.md
documents the API.
"""
