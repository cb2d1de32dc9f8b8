"""Exploration: the sense-map-plan-score-follow loop (§VI.C), the §VI.B ground robot and the
coverage metrics of a run. Algorithms return data; logging goes to a sink the app passes in."""
