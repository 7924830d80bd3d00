"""The state set S (paper 4.1a) and the action set A (4.1b): what every layer above shares."""
