"""The service's fixtures (defined in serve_helpers, beside the helpers the tests import)."""

from serve_helpers import api, db_url, postgres_cluster  # noqa: F401
