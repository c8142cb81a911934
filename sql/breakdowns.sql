-- Accuracy breakdowns by source dataset, object, and (for simulated scenes) gravity, terrain
-- and sun elevation, at the standard cell (IoU > 0.25 and angle difference < 30°).
--
-- Inputs: `matches` and `scenes`. Output: one row per run_id, phase, epoch, checkpoint,
-- subset, dimension and value, with n_images, n_correct, accuracy, mean_best_iou (the best IoU
-- of the top-1 prediction over its ground truths) and mean_angle_err_deg (the angle difference
-- to that best-IoU ground truth); the two means are over images that have ground truth.
-- Dimensions: source, object, gravity_mps2, terrain, sun_elevation_deg (15° bins, e.g.
-- `30-45`); the last three only for scenes with `sim` set.
WITH per_image AS (
  SELECT run_id, phase, epoch, checkpoint, subset, scene_id,
         coalesce(bool_or(iou > 0.25 AND angle_diff_deg < 30), false) AS correct,
         max(iou) AS best_iou,
         first_value(angle_diff_deg ORDER BY iou DESC NULLS LAST) AS angle_err_deg
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset, scene_id
),
dims AS (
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
SELECT p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, d.dimension, d.value,
       count(*) AS n_images,
       count(*) FILTER (WHERE p.correct) AS n_correct,
       CAST(count(*) FILTER (WHERE p.correct) AS DOUBLE) / count(*) AS accuracy,
       avg(p.best_iou) AS mean_best_iou,
       avg(p.angle_err_deg) AS mean_angle_err_deg
FROM per_image p JOIN dims d ON d.scene_id = p.scene_id
GROUP BY p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, d.dimension, d.value
ORDER BY p.run_id, p.phase, p.epoch, p.checkpoint, p.subset, d.dimension, d.value
