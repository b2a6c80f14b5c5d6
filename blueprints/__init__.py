"""Rerun viewer layouts (:mod:`blueprints.review`) and the entity paths the replay logs to
(:mod:`blueprints.paths`)."""

from blueprints.paths import APP_ID

__all__ = ["APP_ID"]
