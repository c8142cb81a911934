-- Dataset card: the size of each subset of each split scheme and fold.
--
-- Inputs: `splits` and `scenes`. Output: one row per scheme, fold and subset with n_scenes and
-- n_objects (distinct object_id; object-wise schemes never share an object between subsets).
SELECT sp.scheme, sp.fold, sp.subset,
       count(*) AS n_scenes,
       count(DISTINCT s.object_id) AS n_objects
FROM splits sp JOIN scenes s ON s.scene_id = sp.scene_id
GROUP BY sp.scheme, sp.fold, sp.subset
ORDER BY sp.scheme, sp.fold, sp.subset
