"""Evaluation back in MuJoCo (``lcla-eval``): the episode runner (one env or N in lockstep with one batched
backbone call per step), agents (lcla policies, the privileged expert), suites, tables and Rerun logging."""
