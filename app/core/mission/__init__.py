"""Missions: one model for every planner's file, the velocity profile, the evaluation."""
