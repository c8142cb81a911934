-- Violin outline: a Gaussian kernel density of the orientation error per IoU threshold.
--
-- The errors are those of `violin.sql` (per image meeting t_iou: the smallest angle difference
-- among its ground truths with IoU > t_iou). They are binned to 0.1° first, so the cost does not
-- grow with the number of images, then the density is evaluated at angle_deg = 0, 1, …, 90:
--   density(x) = Σ_bins count · φ((x − bin) / h) / (n · h),   φ the standard normal density,
-- with Silverman's bandwidth h = 0.9 · min(sd, IQR / 1.34) · n^(−1/5) (sd alone when the IQR is
-- 0), never below 0.5°. Densities are per degree and integrate to 1 over the real line (the
-- mass beyond 0° and 90° is not folded back).
--
-- Input: `matches`. Output: one row per run_id, phase, epoch, checkpoint, subset, t_iou and
-- angle_deg, with n (images meeting t_iou), bandwidth_deg and density; thresholds no image
-- meets have no rows.
WITH iou_thresholds AS (
  SELECT column1 AS t_iou FROM (VALUES (0.05), (0.10), (0.15), (0.20), (0.25), (0.30), (0.35), (0.40), (0.45), (0.50))
),
grid AS (
  SELECT CAST(value AS DOUBLE) AS angle_deg FROM generate_series(0, 90)
),
errors AS (
  SELECT m.run_id, m.phase, m.epoch, m.checkpoint, m.subset, t.t_iou, m.scene_id,
         min(m.angle_diff_deg) AS err
  FROM matches m JOIN iou_thresholds t ON m.iou > t.t_iou
  GROUP BY m.run_id, m.phase, m.epoch, m.checkpoint, m.subset, t.t_iou, m.scene_id
),
spread AS (
  SELECT run_id, phase, epoch, checkpoint, subset, t_iou,
         count(*) AS n,
         coalesce(stddev_samp(err), 0) AS sd,
         percentile_cont(0.75) WITHIN GROUP (ORDER BY err)
           - percentile_cont(0.25) WITHIN GROUP (ORDER BY err) AS iqr
  FROM errors
  GROUP BY run_id, phase, epoch, checkpoint, subset, t_iou
),
bandwidth AS (
  SELECT run_id, phase, epoch, checkpoint, subset, t_iou, n,
         greatest(
           0.9 * (CASE WHEN iqr > 0 THEN least(sd, iqr / 1.34) ELSE sd END) * power(CAST(n AS DOUBLE), -0.2),
           0.5) AS h
  FROM spread
),
bins AS (
  SELECT run_id, phase, epoch, checkpoint, subset, t_iou, round(err * 10) / 10 AS bin, count(*) AS k
  FROM errors
  GROUP BY run_id, phase, epoch, checkpoint, subset, t_iou, round(err * 10) / 10
)
SELECT b.run_id, b.phase, b.epoch, b.checkpoint, b.subset, b.t_iou, g.angle_deg,
       w.n, w.h AS bandwidth_deg,
       sum(b.k * exp(-0.5 * power((g.angle_deg - b.bin) / w.h, 2)))
         / (w.n * w.h * sqrt(2 * pi())) AS density
FROM bins b
JOIN bandwidth w
  ON w.run_id = b.run_id AND w.phase = b.phase AND w.epoch = b.epoch
 AND w.checkpoint = b.checkpoint AND w.subset = b.subset AND w.t_iou = b.t_iou
CROSS JOIN grid g
GROUP BY b.run_id, b.phase, b.epoch, b.checkpoint, b.subset, b.t_iou, g.angle_deg, w.n, w.h
ORDER BY b.run_id, b.phase, b.epoch, b.checkpoint, b.subset, b.t_iou, g.angle_deg
