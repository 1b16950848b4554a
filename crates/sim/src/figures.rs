//! Figures (placeholder until written).
pub fn render_all(_out: &std::path::Path, _preset: &str) -> anyhow::Result<()> {
    anyhow::bail!("figures: not yet implemented")
}
