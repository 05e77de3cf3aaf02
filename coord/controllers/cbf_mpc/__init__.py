"""CBF-MPC: the controller, its NLP and the dual distance barrier."""
