"""Everything that produces episodes: the MuJoCo world, the privileged expert, prompts, recording."""
