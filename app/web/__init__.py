"""The HTTP edge: create_app, authentication, pydantic schemas and one router per resource."""
