"""The study server: many remote people teaching in a browser (``soaprl serve STUDY.toml``).

A package above the core, like the command line: the core never imports it. Needs the
``server`` extra (Starlette, uvicorn, websockets; psycopg for PostgreSQL). See
``docs/studies.md``.
"""
