-- Dataset card: the sample scenes. Every distinct scene once (one copy, however many stages
-- publish it: simulate, then label), ranked within its source by scene_id (a hash: a fair
-- sample), with its PNG.
--
-- Inputs: `scenes`. Output: one row per distinct scene: source, object_id, scene_id, width_px,
-- height_px, png (the RGB image's bytes) and k, its rank within its source (from 1). The
-- report takes up to n scenes in turn from each source: `WHERE k <= n ORDER BY k, source
-- LIMIT n` around this query (`grasp_report::sample_scenes_sql`). The copies are picked after
-- the ranking, partitioned by k as well, so that filter on k reaches the scan of the images.
WITH s AS (
  SELECT scene_id, min(source) AS source, min(object_id) AS object_id
  FROM scenes
  GROUP BY scene_id
),
ranked AS (
  SELECT scene_id, source, object_id,
         row_number() OVER (PARTITION BY source ORDER BY scene_id) AS k
  FROM s
),
copies AS (
  SELECT p.k, p.source, p.object_id, sc.scene_id, sc.width_px, sc.height_px,
         sc.rgb['bytes'] AS png,
         row_number() OVER (PARTITION BY p.k, p.source, sc.scene_id) AS copy
  FROM ranked p JOIN scenes sc ON sc.scene_id = p.scene_id
)
SELECT source, object_id, scene_id, width_px, height_px, png, k
FROM copies
WHERE copy = 1
ORDER BY k, source
