"""robosuite scenes for the semantic-safety tasks (installed as ``neupro_gym.envs``)."""
