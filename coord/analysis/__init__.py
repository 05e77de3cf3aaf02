"""From stored records to findings: metrics, tables, the reproduction report, figures, episode
plots and animations."""
