"""Design studies run through the product's engines (``smric study ...``)."""
