-- Accuracy breakdowns by source dataset, object, and (for simulated scenes) gravity, terrain
-- and sun elevation, at the standard cell (IoU > 0.25 and angle difference < 30°).
--
-- The accuracy rule (schemas/README.md): accuracy and the two means are over the images whose
-- scene has at least one positive ground-truth rectangle; the others are left out and counted
-- in n_no_positive.
--
-- Inputs: `matches` and `scenes`. Output: one row per run_id, phase, epoch, checkpoint,
-- subset, dimension and value, with n_images (predicted images with a positive ground truth),
-- n_no_positive (without one), n_correct, accuracy = n_correct / n_images (NULL when
-- n_images is 0), mean_best_iou (the best IoU of the top-1 prediction over its ground truths)
-- and mean_angle_err_deg (the angle difference to that best-IoU ground truth, the smallest one
-- among equal IoUs).
-- Dimensions: source, object, gravity_mps2, terrain, sun_elevation_deg (15° bins, e.g.
-- `30-45`); the last three only for scenes with `sim` set. A scene that several stages
-- publish (e.g. `simulate` and `label`) counts once.
WITH per_image AS (
  SELECT run_id, phase, epoch, checkpoint, subset, scene_id,
         count(iou) > 0 AS labelled,
         coalesce(bool_or(iou > 0.25 AND angle_diff_deg < 30), false) AS correct,
         max(iou) AS best_iou,
         first_value(angle_diff_deg ORDER BY iou DESC NULLS LAST, angle_diff_deg) AS angle_err_deg
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset, scene_id
),
dims AS (
  SELECT DISTINCT scene_id, dimension, value FROM (
    SELECT scene_id, 'source' AS dimension, source AS value FROM scenes
    UNION ALL
    SELECT scene_id, 'object', object_id FROM scenes
    UNION ALL
    SELECT scene_id, 'gravity_mps2', CAST(round(sim['gravity_mps2'], 2) AS VARCHAR)
    FROM scenes WHERE sim IS NOT NULL
    UNION ALL
    SELECT scene_id, 'terrain', sim['terrain'] FROM scenes WHERE sim IS NOT NULL
    UNION ALL
    SELECT scene_id, 'sun_elevation_deg',
           concat(CAST(CAST(floor(degrees(sim['sun_elevation_rad']) / 15) * 15 AS BIGINT) AS VARCHAR), '-',
                  CAST(CAST(floor(degrees(sim['sun_elevation_rad']) / 15) * 15 + 15 AS BIGINT) AS VARCHAR))
    FROM scenes WHERE sim IS NOT NULL
  )
)
SELECT p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, d.dimension, d.value,
       count(*) FILTER (WHERE p.labelled) AS n_images,
       count(*) FILTER (WHERE NOT p.labelled) AS n_no_positive,
       count(*) FILTER (WHERE p.labelled AND p.correct) AS n_correct,
       CAST(count(*) FILTER (WHERE p.labelled AND p.correct) AS DOUBLE)
         / nullif(count(*) FILTER (WHERE p.labelled), 0) AS accuracy,
       avg(p.best_iou) AS mean_best_iou,
       avg(p.angle_err_deg) AS mean_angle_err_deg
FROM per_image p JOIN dims d ON d.scene_id = p.scene_id
GROUP BY p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, d.dimension, d.value
ORDER BY p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, d.dimension, d.value
