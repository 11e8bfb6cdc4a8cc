"""The building as the site file describes it, for pictures of it (`GET /api/v1/site`)."""
