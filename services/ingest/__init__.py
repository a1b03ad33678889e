"""crowdtrack ingest service (see SPEC section 2); built in a later issue."""
