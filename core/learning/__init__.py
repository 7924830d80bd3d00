"""Section 4.2, Eqn 3 and Eqns 4-8: the action loop, Q-learning, LEM, the fields, LemSoccer-v0 and the trainer."""
