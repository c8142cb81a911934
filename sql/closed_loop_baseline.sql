-- Closed loop beside its baseline, per run, phase, epoch, checkpoint and subset: the lift rate
-- of the executed top-1 predictions and the lift rate of the random Monte-Carlo grasp trials
-- that labelled the same scenes (the `label` stage's `grasps` rows, label_source 'sim_trial',
-- drawn by the reference's random sampler: trial.sampler 'reference'), each with its sample
-- size and 95 % Wilson score interval. The baseline is what a random grasp achieves on those
-- scenes (on the held-out objects when the predictions are of a held-out subset); a model that
-- learned beats it. Trials of the other samplers (antipodal proposals, manual grasps) are no
-- random baseline: they are counted apart (n_trials_all, all_rate).
--
-- Inputs: `executions` (the `execute` stage) and `grasps` (with the label stage's trials).
-- Output: n_executed (executions that ran), n_lifted, success_rate, success_lo, success_hi;
-- n_baseline_scenes (executed scenes that have random trials), n_trials, n_trials_lifted,
-- baseline_rate, baseline_lo, baseline_hi (NULL without random trials); lift_over_baseline =
-- success_rate / baseline_rate; n_trials_all and all_rate over the trials of every sampler.
-- Trial rows that several stages publish count once. The interval treats trials as
-- independent; trials of one scene are not quite.
--
-- Wilson interval of k successes in n trials, z = 1.96:
--   (k + z²/2 ± z·sqrt(k(n − k)/n + z²/4)) / (n + z²).
WITH ran AS (
  SELECT run_id, phase, epoch, checkpoint, subset, scene_id, success
  FROM executions
  WHERE executed
),
model AS (
  SELECT run_id, phase, epoch, checkpoint, subset,
         count(*) AS n_executed,
         sum(CASE WHEN success THEN 1 ELSE 0 END) AS n_lifted
  FROM ran
  GROUP BY run_id, phase, epoch, checkpoint, subset
),
trials AS (
  SELECT DISTINCT scene_id, grasp_index, x_px, y_px, width_px, theta_rad, success,
         trial['sampler'] AS sampler
  FROM grasps
  WHERE label_source = 'sim_trial'
),
per_scene AS (
  SELECT scene_id,
         sum(CASE WHEN sampler = 'reference' THEN 1 ELSE 0 END) AS n,
         sum(CASE WHEN sampler = 'reference' AND success THEN 1 ELSE 0 END) AS k,
         count(*) AS n_all,
         sum(CASE WHEN success THEN 1 ELSE 0 END) AS k_all
  FROM trials
  GROUP BY scene_id
),
base AS (
  SELECT r.run_id, r.phase, r.epoch, r.checkpoint, r.subset,
         count(p.scene_id) FILTER (WHERE p.n > 0) AS n_baseline_scenes,
         coalesce(sum(p.n), 0) AS n_trials,
         coalesce(sum(p.k), 0) AS n_trials_lifted,
         coalesce(sum(p.n_all), 0) AS n_trials_all,
         coalesce(sum(p.k_all), 0) AS n_trials_all_lifted
  FROM (SELECT DISTINCT run_id, phase, epoch, checkpoint, subset, scene_id FROM ran) r
  LEFT JOIN per_scene p ON p.scene_id = r.scene_id
  GROUP BY r.run_id, r.phase, r.epoch, r.checkpoint, r.subset
),
joined AS (
  SELECT m.run_id, m.phase, m.epoch, m.checkpoint, m.subset,
         CAST(m.n_executed AS DOUBLE) AS n, CAST(m.n_lifted AS DOUBLE) AS k,
         CAST(b.n_trials AS DOUBLE) AS bn, CAST(b.n_trials_lifted AS DOUBLE) AS bk,
         m.n_executed, m.n_lifted, b.n_baseline_scenes, b.n_trials, b.n_trials_lifted,
         b.n_trials_all, b.n_trials_all_lifted
  FROM model m
  JOIN base b
    ON b.run_id = m.run_id AND b.phase = m.phase AND b.epoch = m.epoch
   AND b.checkpoint = m.checkpoint AND b.subset = m.subset
)
SELECT run_id, phase, epoch, checkpoint, subset,
       n_executed, n_lifted,
       k / n AS success_rate,
       greatest(0.0, (k + 1.959964 * 1.959964 / 2 - 1.959964 * sqrt(k * (n - k) / n + 1.959964 * 1.959964 / 4))
         / (n + 1.959964 * 1.959964)) AS success_lo,
       least(1.0, (k + 1.959964 * 1.959964 / 2 + 1.959964 * sqrt(k * (n - k) / n + 1.959964 * 1.959964 / 4))
         / (n + 1.959964 * 1.959964)) AS success_hi,
       n_baseline_scenes, n_trials, n_trials_lifted,
       CASE WHEN bn > 0 THEN bk / bn END AS baseline_rate,
       CASE WHEN bn > 0 THEN
         greatest(0.0, (bk + 1.959964 * 1.959964 / 2 - 1.959964 * sqrt(bk * (bn - bk) / bn + 1.959964 * 1.959964 / 4))
           / (bn + 1.959964 * 1.959964)) END AS baseline_lo,
       CASE WHEN bn > 0 THEN
         least(1.0, (bk + 1.959964 * 1.959964 / 2 + 1.959964 * sqrt(bk * (bn - bk) / bn + 1.959964 * 1.959964 / 4))
           / (bn + 1.959964 * 1.959964)) END AS baseline_hi,
       CASE WHEN bk > 0 THEN (k / n) / (bk / bn) END AS lift_over_baseline,
       n_trials_all,
       CASE WHEN n_trials_all > 0 THEN CAST(n_trials_all_lifted AS DOUBLE) / n_trials_all END
         AS all_rate
FROM joined
ORDER BY run_id, phase, epoch, checkpoint, subset
