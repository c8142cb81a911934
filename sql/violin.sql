-- Violin statistics: orientation error per IoU threshold.
--
-- For each IoU threshold t_iou = 0.05, 0.10, …, 0.50, the images "meeting" it are those whose
-- top-1 prediction has IoU > t_iou with at least one ground-truth rectangle; an image's
-- orientation error at t_iou is the smallest angle difference (degrees, modulo 180°) among
-- those ground truths. Over the images meeting t_iou: quartiles (linear interpolation,
-- `percentile_cont`), Tukey whiskers (the most extreme errors within 1.5 IQR of the box), min,
-- max and mean; and the share of the images that meet t_iou (the bars under the violins).
-- As for accuracy (schemas/README.md), the images are those whose scene has at least one
-- positive ground-truth rectangle: n_images counts them, n_no_positive the others (left out).
-- The violin outline is `violin_density.sql`.
--
-- Input: `matches`. Output: one row per run_id, phase, epoch, checkpoint, subset and t_iou;
-- the statistics are NULL where no image meets the threshold.
WITH iou_thresholds AS (
  SELECT column1 AS t_iou FROM (VALUES (0.05), (0.10), (0.15), (0.20), (0.25), (0.30), (0.35), (0.40), (0.45), (0.50))
),
images AS (
  SELECT run_id, phase, epoch, checkpoint, subset,
         count(DISTINCT scene_id) FILTER (WHERE iou IS NOT NULL) AS n_images,
         count(DISTINCT scene_id) - count(DISTINCT scene_id) FILTER (WHERE iou IS NOT NULL)
           AS n_no_positive
  FROM matches
  GROUP BY run_id, phase, epoch, checkpoint, subset
),
errors AS (
  SELECT m.run_id, m.phase, m.epoch, m.checkpoint, m.subset, t.t_iou, m.scene_id,
         min(m.angle_diff_deg) AS err
  FROM matches m JOIN iou_thresholds t ON m.iou > t.t_iou
  GROUP BY m.run_id, m.phase, m.epoch, m.checkpoint, m.subset, t.t_iou, m.scene_id
),
quartiles AS (
  SELECT run_id, phase, epoch, checkpoint, subset, t_iou,
         count(*) AS n_meeting,
         percentile_cont(0.25) WITHIN GROUP (ORDER BY err) AS q1,
         percentile_cont(0.5) WITHIN GROUP (ORDER BY err) AS median,
         percentile_cont(0.75) WITHIN GROUP (ORDER BY err) AS q3,
         min(err) AS min_err,
         max(err) AS max_err,
         avg(err) AS mean_err
  FROM errors
  GROUP BY run_id, phase, epoch, checkpoint, subset, t_iou
),
whiskers AS (
  SELECT q.run_id, q.phase, q.epoch, q.checkpoint, q.subset, q.t_iou,
         min(e.err) FILTER (WHERE e.err >= q.q1 - 1.5 * (q.q3 - q.q1)) AS whisker_low,
         max(e.err) FILTER (WHERE e.err <= q.q3 + 1.5 * (q.q3 - q.q1)) AS whisker_high
  FROM quartiles q
  JOIN errors e
    ON e.run_id = q.run_id AND e.phase = q.phase AND e.epoch = q.epoch
   AND e.checkpoint = q.checkpoint AND e.subset = q.subset AND e.t_iou = q.t_iou
  GROUP BY q.run_id, q.phase, q.epoch, q.checkpoint, q.subset, q.t_iou
)
SELECT i.run_id, i.phase, i.epoch, i.checkpoint, i.subset, t.t_iou,
       i.n_images, i.n_no_positive,
       coalesce(q.n_meeting, 0) AS n_meeting,
       CAST(coalesce(q.n_meeting, 0) AS DOUBLE) / nullif(i.n_images, 0) AS share,
       q.q1, q.median, q.q3, w.whisker_low, w.whisker_high, q.min_err, q.max_err, q.mean_err
FROM images i
CROSS JOIN iou_thresholds t
LEFT JOIN quartiles q
  ON q.run_id = i.run_id AND q.phase = i.phase AND q.epoch = i.epoch
 AND q.checkpoint = i.checkpoint AND q.subset = i.subset AND q.t_iou = t.t_iou
LEFT JOIN whiskers w
  ON w.run_id = i.run_id AND w.phase = i.phase AND w.epoch = i.epoch
 AND w.checkpoint = i.checkpoint AND w.subset = i.subset AND w.t_iou = t.t_iou
ORDER BY i.run_id, i.phase, i.epoch, i.checkpoint, i.subset, t.t_iou
