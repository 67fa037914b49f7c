"""Controllers: the learned policy, the rule engine, the hybrid state machines, the oracle."""
