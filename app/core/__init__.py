"""The paper's mathematics and the mission model: pure numpy/scipy, no I/O.

Sign convention, kept everywhere in the project: velocities are NED, so the vertical
velocity ``v_v_mps`` is positive DOWNWARD (climbing is ``v_v_mps < 0``), and the
horizontal speed ``v_h_mps`` is a non-negative magnitude.

Nothing in this package may import the web, database or vehicle-link layers
(FastAPI, SQLAlchemy, MAVSDK, pymavlink, pyulog); ``tests/core/test_purity.py`` checks it.
"""
