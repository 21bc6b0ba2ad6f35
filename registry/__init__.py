"""The arfsec registry server: publish and pull ARF avatars through a TUF-signed index.

`arf registry init|serve|gc` (`registry.cli`); the HTTP API is `registry.app.create_app` over
`registry.service.Registry`. It runs on SQLite and files by default and on PostgreSQL and S3
for scale-out, with one code path (docs/registry.md). The server uses only arfsec's public API
(validation, verification, countersigning); arfsec never imports it.
"""
