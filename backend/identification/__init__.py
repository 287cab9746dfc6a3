"""System identification (thesis Ch. 2), pure: excitation plans, the offline driver,
frequency responses by the bandpass-filter method with RLS, Nelder-Mead transfer-function
fits, and the analyses of Algorithms I and II and of the friction ramps."""
