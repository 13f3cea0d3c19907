"""Missions: one model for every planner's file, the velocity profile, the evaluation.

* :mod:`.parse`: ``parse_mission_text``, ``mission_from_items``, ``mission_from_native``,
  ``read_mission_file``, ``MissionError``.
* :mod:`.legs`: ``plan_legs`` (the mission as the autopilot flies it), ``Leg``.
* :mod:`.profile`: ``velocity_profile`` (segments of Eq. (17)), ``VelocityProfile``.
* :mod:`.evaluate`: ``evaluate_mission`` (Eqs. (17), (34)-(39) and beyond), ``MissionEvaluation``.
"""
