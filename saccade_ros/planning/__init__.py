"""Active-inference planner: generative model, inference, policy selection, backends."""
