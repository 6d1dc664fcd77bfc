"""`qlearn serve`: live bandit decisions from the bandit floor's own strategies.

    qlearn serve keys create --role admin            # a key, shown once
    qlearn serve --db serve.sqlite --port 8000       # or --db postgresql://user@host/db

    from qlearn.serve import Client
    client = Client("http://127.0.0.1:8000", key)
    decision = client.decide("homepage-ads", context={...})
    client.reward(decision["decision_id"], 1)

The pieces: `app` (the HTTP shell, the dashboard at `/`), `service` (the database thread, its
micro-batches, reconnection, the warming thread), `learner` (the strategy state and its compiled
select / probs / update), `database` and `schema` (SQLite or PostgreSQL, versioned), `keys` and
`key_store` (roles, ids, revocation), `experiments` (settings and limits), `operations`, `stats`,
`metrics`, `connections` (head timeouts), `client`, `rehearsal` (`qlearn bandit simulate
--against URL`), `pgtemp` (throwaway PostgreSQL clusters) and the vendored `static/` assets.
"""


def __getattr__(name):
    if name == "Client":  # imported on use: the package itself stays light
        from qlearn.serve.client import Client

        return Client
    raise AttributeError(name)
