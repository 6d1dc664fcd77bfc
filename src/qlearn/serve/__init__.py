"""`qlearn serve`: live bandit decisions from the bandit floor's own strategies.

    qlearn serve keys create --role admin            # a key, shown once
    qlearn serve --db serve.sqlite --port 8000       # or --db postgresql://user@host/db

    from qlearn.serve import Client
    client = Client("http://127.0.0.1:8000", key)
    decision = client.decide("homepage-ads", context={...})
    client.reward(decision["decision_id"], 1)

The pieces: `app` (the HTTP shell), `service` (the database thread and its micro-batches),
`learner` (the strategy state and its compiled select / probs / update), `database` and `schema`
(SQLite or PostgreSQL, versioned), `keys`, `experiments`, `operations`, `stats`, `metrics`,
`client`, `rehearsal` (`qlearn bandit simulate --against URL`) and `cli`.
"""


def __getattr__(name):
    if name == "Client":  # imported on use: the package itself stays light
        from qlearn.serve.client import Client

        return Client
    raise AttributeError(name)
