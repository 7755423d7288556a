"""The model: the two arms, the payload and the contact (parameters and closed-form dynamics),
the scenario, the gains and the control laws."""
