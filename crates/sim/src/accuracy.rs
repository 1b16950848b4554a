//! Accuracy (placeholder until written).
pub fn report(_s: &crate::scenario::Scenario) -> anyhow::Result<()> {
    anyhow::bail!("accuracy: not yet implemented")
}
