-- Dataset card: what each source contributes.
--
-- Every scene counts once: each is published by the one stage that owns it (`simulate`,
-- `ingest`, an augment stage for its copies), and scenes are taken by distinct scene_id, grasp
-- rows by distinct content, so that a report listing the same data twice still counts it once.
--
-- Inputs: `scenes` and `grasps`. Output: one row per source with n_scenes (distinct
-- scene_id), n_objects, n_labelled_scenes (scenes with at least one grasp row), n_grasps,
-- n_positive (success), positives_per_labelled_scene and n_augmented (scenes that are
-- augmented copies).
WITH s AS (
  SELECT scene_id, min(source) AS source, min(object_id) AS object_id,
         bool_or(augment_of IS NOT NULL) AS augmented
  FROM scenes
  GROUP BY scene_id
),
gr AS (
  SELECT DISTINCT scene_id, grasp_index, x_px, y_px, width_px, jaw_px, theta_rad, success,
         label_source
  FROM grasps
),
g AS (
  SELECT scene_id, count(*) AS n_grasps, count(*) FILTER (WHERE success) AS n_positive
  FROM gr
  GROUP BY scene_id
)
SELECT s.source,
       count(*) AS n_scenes,
       count(DISTINCT s.object_id) AS n_objects,
       count(g.scene_id) AS n_labelled_scenes,
       coalesce(sum(g.n_grasps), 0) AS n_grasps,
       coalesce(sum(g.n_positive), 0) AS n_positive,
       CAST(coalesce(sum(g.n_positive), 0) AS DOUBLE) / nullif(count(g.scene_id), 0)
         AS positives_per_labelled_scene,
       count(*) FILTER (WHERE s.augmented) AS n_augmented
FROM s LEFT JOIN g ON g.scene_id = s.scene_id
GROUP BY s.source
ORDER BY s.source
