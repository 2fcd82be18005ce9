description: "DrQ on DQN (random shift, pad 4; target averaged over K=2 shifted next observations, Q loss over M=2 shifted observations) with ResNet-18 on ViZDoom medikit"
base: vizdoom/medikit-dqn
agent: {augment: shift, augment_pad: 4, k_target: 2, m_q: 2}
