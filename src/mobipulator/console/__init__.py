"""The browser console: a local web application to see the desk, put the goal where you want
it, plan, run the task live (in simulation or on the robot) and stop it at any time.

:class:`~mobipulator.console.session.Console` holds the state and runs the library's parts;
:func:`~mobipulator.console.app.create_app` is its Starlette app (the page, the JSON API, the
WebSocket); :func:`~mobipulator.console.server.serve` runs it on uvicorn. The web stack is the
``console`` extra (``pip install 'mobipulator[console]'``); docs/console.md documents the API.

Modules: :mod:`.session` (the state and the runs), :mod:`.document` (the scenario being edited),
:mod:`.live` (the world paced to the wall clock), :mod:`.robot` (the robot as the world),
:mod:`.app` (the Starlette app), :mod:`.server` (uvicorn).
"""
