"""Training: behaviour-cloning warm start from the teacher, then PPO (stable-baselines3)
with the paper's hyper-parameters and curriculum; PD gain tuning; policy export."""
