"""The operator's web HMI: live video with overlays, telemetry and controls in a browser.

``HmiServer`` (``ground.hmi.server``) serves the page and the video over aiohttp on
its own thread; ``HmiBridge`` (``ground.hmi.bridge``) hooks it to a running
``ground.mission.session.Session``.  The page itself (HTML, JS, CSS) is package data
in ``ground/hmi/static/``: plain files, no build step.
"""
