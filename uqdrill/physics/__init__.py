"""The deterministic drillstring model (Cunha Jr, Soize & Sampaio, ENOC 2014): one staircase.

    params  ->  fe  ->  rom  ->  forces  ->  integrate  ->  simulation  ->  model

``params`` (Parameters, presets, units), ``fe`` (Timoshenko elements, assembly, boundary
conditions), ``rom`` (modes, reduced basis, reduced operators, random reduced matrices),
``forces`` (the force laws, compiled and plain), ``integrate`` (the Newmark kernel, its NumPy
twin, the solver), ``simulation`` (one run -> an xarray Dataset and its quantities of interest;
the results collected by ``collect``, the quantities over the window by ``window``, under the names,
units and long names of the output catalogue ``outputs``),
``model`` (the drillstring as a study model), ``face`` (the model's study face: what the study layer
asks of the drillstring, the one module of the physics it imports), ``random_matrices`` (the SG+ ensemble of the
nonparametric approach) and ``determinism`` (one BLAS thread). The stochastic layer
(``study``, ``store``, ``stats``, ``report``) sits beside it and knows no physics beyond the
model's study face.

The old import paths (``uqdrill.params``, ``uqdrill.integrate.solver``, ...) still work for
one release with a DeprecationWarning (:mod:`uqdrill._moved`).
"""
