"""The paper's experiments: each a function of configs and seeds, with tables and figures."""
