"""Agents (docs/experiments.md §1-3): action spaces, candidate building and execution, oracles, agent networks.

Modules are imported directly (no eager imports here, so the torch-free parts stay light):
`types` (shared vocabulary), `action_spaces`, `candidates`, `execution`, `oracles`, `augment`, `random_policy`, `rollout`.
"""
