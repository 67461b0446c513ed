-- The result payload as `json` (kept as the text received, checked for JSON syntax) compressed
-- with lz4, instead of `jsonb` compressed with pglz: measured on this project's 47 KB results,
-- the jsonb conversion and pglz compression were most of PostgreSQL's cost per stored result
-- (docs/plant.md, "Ingest cost"). `payload->'field'` and `->>` work on json as on jsonb.
-- On an existing database this rewrites the table once.
ALTER TABLE result ALTER COLUMN payload TYPE json USING payload::json;
ALTER TABLE result ALTER COLUMN payload SET COMPRESSION lz4;
