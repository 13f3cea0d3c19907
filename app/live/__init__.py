"""Live monitoring in the server: vehicle sessions, the fan-out hub, flight recording.

* :mod:`app.live.hub`: estimates to browsers (bounded per-client queues, oldest dropped)
  and, with ``REDIS_URL``, across server processes over Redis pub/sub.
* :mod:`app.live.recorder`: flights, their samples and estimates into the database in
  batches.
* :mod:`app.live.manager`: the sessions this process holds.
* :mod:`app.live.routes`: ``POST /api/vehicles/{id}/connect`` and ``/disconnect``,
  ``GET /api/vehicles/{id}/live``, ``GET /api/live``, ``GET /api/flights``,
  ``GET /api/flights/{id}``, ``/ws/vehicles/{id}`` and ``/ws/fleet``.

The message format is documented in :mod:`app.vehicles.estimate`.
"""
