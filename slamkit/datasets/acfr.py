"""ACFR recorded datasets (Victoria Park, Sydney Car Park): converters and registration."""
