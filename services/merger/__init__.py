"""crowdtrack merger service (see SPEC section 2); built in a later issue."""
