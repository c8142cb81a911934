-- Dataset card: what each source contributes.
--
-- Inputs: `scenes` and `grasps`. Output: one row per source with n_scenes, n_objects,
-- n_labelled_scenes (scenes with at least one grasp row), n_grasps, n_positive (success),
-- positives_per_labelled_scene and n_augmented (scenes that are augmented copies).
WITH g AS (
  SELECT scene_id, count(*) AS n_grasps, count(*) FILTER (WHERE success) AS n_positive
  FROM grasps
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
       count(*) FILTER (WHERE s.augment_of IS NOT NULL) AS n_augmented
FROM scenes s LEFT JOIN g ON g.scene_id = s.scene_id
GROUP BY s.source
ORDER BY s.source
