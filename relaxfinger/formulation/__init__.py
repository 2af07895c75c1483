"""The posture problem as optimisation: the lifted problem's convex relaxation (an LP), the
active-set polish and its KKT certificate, the feasibility LPs, and the direct NLP shared
by the direct methods and the certificate."""
