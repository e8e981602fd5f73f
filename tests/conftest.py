import jax
import pytest

# Closed-form and finite-difference checks run in float64; rollouts choose their dtype
# through LipmConfig.dtype.
jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session")
def params():
    import capjax as cj
    return cj.ControllerParams()


@pytest.fixture(scope="session")
def gait():
    import capjax as cj
    return cj.GaitParams()
