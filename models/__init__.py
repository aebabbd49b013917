"""Training (env, networks, TD3), ONNX export and the shipped models with their model cards."""
